"""Play data, labels and the affordance detector (docs/data-format.md, docs/python.md)."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Sequence

import numpy as np

from . import _core

_EPISODE_FILE = re.compile(r"episode_(\d+)\.npz")


def _episode_of(path: Path) -> int:
    match = _EPISODE_FILE.fullmatch(path.name)
    if match is None:
        raise ValueError(f"{path}: not an episode file (expected episode_NNNNNN.npz)")
    return int(match.group(1))


def _existing(path: str | os.PathLike) -> Path:
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: No such file or directory")
    return path


def read_episode(
    path: str | os.PathLike, episode: int | None = None, ground_truth: bool = False
) -> dict:
    """One play-data episode as a dict of numpy arrays, checked like ``vapo`` checks it.

    ``path`` is an episode file (``DATA/episodes/episode_000003.npz``) or the dataset folder
    with ``episode``. Keys: ``frame_index``, ``time``, ``tcp_pos``, ``tcp_quat_xyzw``,
    ``tcp_euler``, ``gripper_width``, ``gripper_closed``, ``joints``, ``actions``,
    ``rel_actions``, ``rgb_static`` / ``rgb_gripper`` (T, H, W, 3) uint8, ``depth_static`` /
    ``depth_gripper`` (T, H, W) float32 metres, ``static_calibration`` and
    ``gripper_calibration`` (dicts: K, extrinsic, ...). With ``ground_truth`` (evaluation
    only) also ``seg_static``, ``seg_gripper``, ``object_poses``, ``object_in_grip``,
    ``drawer_opening`` and ``object_names``.
    """
    path = _existing(path)
    if path.is_dir():
        if episode is None:
            raise ValueError(f"{path} is a dataset folder: pass episode=")
        dataset = path
    else:
        dataset, episode = path.parent.parent, _episode_of(path)
    out = _core.read_episode(str(dataset), episode, ground_truth)
    for camera in ("static", "gripper"):
        out[f"{camera}_calibration"] = json.loads(out.pop(f"{camera}_calibration_json"))
    return out


def read_labels(
    path: str | os.PathLike, camera: str | None = None, episode: int | None = None
) -> dict:
    """One camera's labels of one episode as a dict of numpy arrays.

    ``path`` is a label file (``LABELS/static/episode_000003.npz``) or the label folder with
    ``camera`` and ``episode``. Keys: ``gray`` (N, H, W) uint8, ``frame_index`` (N,),
    ``centre_offsets`` (N + 1,), ``centres`` (K, 2) float32 (row, col; frame i's are
    ``centres[centre_offsets[i]:centre_offsets[i + 1]]``), ``split`` and ``radius_px``.
    """
    path = _existing(path)
    if path.is_dir():
        if camera is None or episode is None:
            raise ValueError(f"{path} is a label folder: pass camera= and episode=")
        labels = path
    else:
        labels, camera, episode = path.parent.parent, path.parent.name, _episode_of(path)
    return _core.read_labels(str(labels), camera, episode)


class AffordanceDetector:
    """The latest model of an affordance training run (``vapo train-affordance --out RUN``)
    with its Hough voting, on ``device`` "cpu", "cuda" or "auto"."""

    def __init__(self, run_dir: str | os.PathLike, device: str = "cpu") -> None:
        self._core = _core.AffordanceDetector(str(_existing(run_dir)), device)

    @property
    def camera(self) -> str:
        """"static" or "gripper": the camera the model was trained for."""
        return self._core.camera

    @property
    def image_shape(self) -> tuple[int, int]:
        """(H, W): the image size the model takes."""
        return self._core.image_shape

    def detect(
        self,
        rgb: np.ndarray,
        depth: np.ndarray,
        camera: dict | None = None,
        tcp_pose: Sequence[float] | np.ndarray | None = None,
    ) -> dict:
        """Affordance regions in one image: ``mask`` (H, W) bool, ``probability`` (H, W),
        ``directions`` (H, W, 2) unit (row, col) vectors towards the centre, ``centres``
        (K, 2) pixel (row, col), ``points`` (K, 3) world metres (NaN where no depth lies
        near the centre), ``scores``, ``robustness``, ``n_pixels``, sorted by robustness.

        ``rgb`` (H, W, 3) uint8, ``depth`` (H, W) metres. The camera is ``camera`` (a
        ``cameras.json`` entry: width, height, K, world_T_cam, near, far; see
        ``VapoEnv.camera_calibration``), else the simulator's: the static camera for a static
        model, for a gripper model the gripper camera at ``tcp_pose`` (x, y, z, qx, qy, qz,
        qw, e.g. ``obs["robot_state"][:7]``).
        """
        calibration = None
        if camera is not None:
            calibration = json.dumps(
                {k: np.asarray(v).tolist() if not isinstance(v, (int, float)) else v
                 for k, v in camera.items()}
            )
        pose = None if tcp_pose is None else [float(v) for v in np.asarray(tcp_pose).ravel()]
        rgb = np.asarray(rgb)
        if rgb.dtype != np.uint8:
            raise ValueError(f"rgb must be uint8 (H, W, 3), got {rgb.dtype}")
        depth = np.asarray(depth, dtype=np.float32)
        return self._core.detect(rgb, depth, calibration, pose)
