"""Play data, labels and the affordance detector from Python, against the files numpy reads
alone and the simulator's cameras."""

import shutil

import numpy as np
import pytest

import vapo


def test_read_episode_returns_the_documented_arrays_of_the_npz(small_dataset):
    path = small_dataset["play"] / "episodes" / "episode_000001.npz"
    episode = vapo.read_episode(path)
    raw = np.load(path)
    for key in ("frame_index", "time", "tcp_pos", "tcp_quat_xyzw", "tcp_euler", "gripper_width",
                "gripper_closed", "joints", "actions", "rel_actions", "rgb_static", "rgb_gripper"):
        np.testing.assert_array_equal(episode[key], raw[key], err_msg=key)
        assert episode[key].dtype == raw[key].dtype, key
    for camera in ("static", "gripper"):
        depth = episode[f"depth_{camera}"]
        assert depth.dtype == np.float32
        np.testing.assert_allclose(depth, raw[f"depth_{camera}_mm"] / 1000.0, atol=1e-6)
    assert episode["rgb_static"].shape == (160, 200, 200, 3)
    assert episode["static_calibration"]["width"] == 200
    same = vapo.read_episode(small_dataset["play"], episode=1)
    np.testing.assert_array_equal(same["joints"], episode["joints"])
    truth = vapo.read_episode(path, ground_truth=True)
    assert truth["seg_static"].shape == (160, 200, 200)
    assert truth["object_poses"].shape[0] == 160 and len(truth["object_names"]) == truth["object_poses"].shape[1]


def test_read_labels_returns_the_stored_label_arrays(small_dataset):
    path = small_dataset["labels"] / "static" / "episode_000000.npz"
    labels = vapo.read_labels(path)
    raw = np.load(path)
    np.testing.assert_array_equal(labels["gray"], raw["gray"])
    np.testing.assert_array_equal(labels["frame_index"], raw["frame_index"])
    np.testing.assert_array_equal(labels["centre_offsets"], raw["centre_offsets"])
    np.testing.assert_array_equal(labels["centres"], raw["centres"])
    assert labels["centre_offsets"][-1] == len(labels["centres"]) > 0
    assert labels["split"] in ("training", "validation")
    by_folder = vapo.read_labels(small_dataset["labels"], camera="gripper", episode=0)
    assert by_folder["gray"].shape[1:] == (64, 64)


def test_bad_files_are_python_exceptions_naming_the_file(small_dataset, tmp_path):
    with pytest.raises(FileNotFoundError):
        vapo.read_episode(tmp_path / "episodes" / "episode_000000.npz")
    copy = tmp_path / "play"
    shutil.copytree(small_dataset["play"], copy)
    target = copy / "episodes" / "episode_000000.npz"
    target.write_bytes(target.read_bytes()[:5000])
    with pytest.raises(ValueError, match="episode_000000.npz"):
        vapo.read_episode(target)
    with pytest.raises(ValueError, match="there is no episode 7"):
        vapo.read_episode(copy, episode=7)
    with pytest.raises(FileNotFoundError):
        vapo.AffordanceDetector(tmp_path / "no_run")
    with pytest.raises(ValueError, match="unknown camera"):
        vapo.read_labels(small_dataset["labels"], camera="side", episode=0)


def test_the_detector_finds_regions_and_both_ways_of_naming_the_camera_agree(small_dataset):
    detector = vapo.AffordanceDetector(small_dataset["run"])
    assert detector.camera == "gripper" and detector.image_shape == (64, 64)
    env = vapo.make("lift", cameras=("gripper",))
    obs, _ = env.reset(seed=1)
    by_pose = detector.detect(obs["rgb_gripper"], obs["depth_gripper"],
                              tcp_pose=obs["robot_state"][:7])
    by_calibration = detector.detect(obs["rgb_gripper"], obs["depth_gripper"],
                                     camera=env.camera_calibration("gripper"))
    assert by_pose["mask"].shape == (64, 64) and by_pose["mask"].dtype == bool
    assert by_pose["directions"].shape == (64, 64, 2)
    np.testing.assert_array_equal(by_pose["mask"], by_pose["probability"] > 0.5)
    k = len(by_pose["centres"])
    assert by_pose["points"].shape == (k, 3) and by_pose["scores"].shape == (k,)
    np.testing.assert_array_equal(by_pose["centres"], by_calibration["centres"])
    np.testing.assert_allclose(by_pose["points"], by_calibration["points"], atol=1e-6)
    with pytest.raises(ValueError, match="tcp_pose"):
        detector.detect(obs["rgb_gripper"], obs["depth_gripper"])
    with pytest.raises(ValueError, match="uint8"):
        detector.detect(obs["rgb_gripper"].astype(np.float32), obs["depth_gripper"], tcp_pose=obs["robot_state"][:7])
    with pytest.raises(ValueError, match="64x64"):
        static = vapo.make("lift", cameras=("static",)).reset(seed=0)[0]
        detector.detect(static["rgb_static"], static["depth_static"], tcp_pose=obs["robot_state"][:7])
