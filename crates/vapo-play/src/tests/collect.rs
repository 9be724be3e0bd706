//! Collection: determinism, resuming after a crash, and what the teleoperator does.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use vapo_sim::env::Env;
use vapo_sim::scene::SceneKind;

use super::scratch_dir;
use crate::episode::{Episode, TeleopEvent};
use crate::format::{episode_file, ground_truth_file, MANIFEST_FILE};
use crate::reader::Dataset;
use crate::recorder::{collect, record_episode, CollectConfig, CollectError, Scenes};
use crate::teleop::TeleopConfig;

fn small_config(frames: usize) -> CollectConfig {
    let mut cfg = CollectConfig {
        frames_per_episode: frames,
        ..CollectConfig::default()
    };
    cfg.env.scene.n_objects = 3;
    cfg
}

/// Every file under `dir`, by relative path.
fn files(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                let bytes = std::fs::read(&path).unwrap();
                out.insert(path.strip_prefix(dir).unwrap().to_path_buf(), bytes);
            }
        }
    }
    out
}

#[test]
fn same_seed_gives_identical_files_and_a_crashed_run_resumes_to_them() {
    let cfg = small_config(40);
    let (a, b) = (scratch_dir("collect-a"), scratch_dir("collect-b"));
    let first = collect(&a, &cfg, 3, 5, &mut |_| {}).unwrap();
    collect(&b, &cfg, 3, 5, &mut |_| {}).unwrap();
    let reference = files(&a);
    assert_eq!(reference.len(), 1 + 3 * 3, "{:?}", reference.keys());
    assert!(reference == files(&b), "two runs with one seed differ");

    // A crash while writing episode 2: its npz never got renamed into place, a temporary is
    // left behind, and the manifest lists episodes 0 and 1 only.
    std::fs::remove_file(b.join(episode_file(2))).unwrap();
    std::fs::write(b.join("episodes/episode_000002.npz.tmp4242"), b"partial").unwrap();
    let mut listed: serde_json::Value =
        serde_json::from_slice(&std::fs::read(b.join(MANIFEST_FILE)).unwrap()).unwrap();
    listed["episodes"].as_array_mut().unwrap().truncate(2);
    std::fs::write(b.join(MANIFEST_FILE), serde_json::to_vec(&listed).unwrap()).unwrap();
    let mut progress = Vec::new();
    let resumed = collect(&b, &cfg, 3, 5, &mut |p| progress.push(p.skipped)).unwrap();
    assert_eq!(progress, vec![true, true, false]);
    assert_eq!(resumed.collected_episodes, 1);
    assert!(reference == files(&b), "the resumed dataset differs");
    assert_eq!(
        (resumed.frames, resumed.grasp_attempts, resumed.interactions),
        (first.frames, first.grasp_attempts, first.interactions)
    );

    // Another seed is a different dataset.
    let c = scratch_dir("collect-c");
    collect(&c, &cfg, 1, 6, &mut |_| {}).unwrap();
    assert_ne!(
        files(&c)[Path::new(&episode_file(0))],
        reference[Path::new(&episode_file(0))]
    );
}

#[test]
fn a_damaged_episode_is_collected_again_to_its_original_bytes() {
    let cfg = small_config(30);
    let dir = scratch_dir("collect-damaged");
    collect(&dir, &cfg, 3, 8, &mut |_| {}).unwrap();
    let reference = files(&dir);
    let npz = dir.join(episode_file(1));
    let bytes = std::fs::read(&npz).unwrap();
    std::fs::write(&npz, &bytes[..bytes.len() - 100]).unwrap();
    std::fs::remove_file(dir.join(ground_truth_file(2))).unwrap();
    let mut reasons = Vec::new();
    let resumed = collect(&dir, &cfg, 3, 8, &mut |p| {
        reasons.push(p.recollected.clone())
    })
    .unwrap();
    assert_eq!(
        (resumed.collected_episodes, resumed.recollected_episodes),
        (2, 2)
    );
    assert_eq!(reasons[0], None);
    let why = |k: usize| reasons[k].clone().unwrap();
    assert!(
        why(1).contains("episode_000001.npz") && why(1).contains("SHA-256"),
        "{}",
        why(1)
    );
    assert!(
        why(2).contains("ground_truth/episode_000002.npz") && why(2).contains("os error 2"),
        "{}",
        why(2)
    );
    assert!(reference == files(&dir), "the collected-again files differ");
    let again = collect(&dir, &cfg, 3, 8, &mut |_| {}).unwrap();
    assert_eq!(
        (again.collected_episodes, again.recollected_episodes),
        (0, 0)
    );
}

#[test]
fn a_version_1_dataset_resumes_to_the_checksummed_files_of_a_fresh_run() {
    let cfg = small_config(30);
    let (old, fresh) = (scratch_dir("collect-v1"), scratch_dir("collect-v2"));
    collect(&old, &cfg, 2, 9, &mut |_| {}).unwrap();
    collect(&fresh, &cfg, 3, 9, &mut |_| {}).unwrap();
    // The manifest as format version 1 wrote it: no checksums.
    let path = old.join(MANIFEST_FILE);
    let mut manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    manifest["format_version"] = 1.into();
    for entry in manifest["episodes"].as_array_mut().unwrap() {
        entry.as_object_mut().unwrap().remove("sha256");
    }
    std::fs::write(&path, serde_json::to_vec_pretty(&manifest).unwrap()).unwrap();
    assert_eq!(Dataset::open(&old).unwrap().len(), 2);
    // Unrecorded episodes are read back whole: a truncated one is collected again.
    let npz = old.join(episode_file(0));
    let bytes = std::fs::read(&npz).unwrap();
    std::fs::write(&npz, &bytes[..bytes.len() / 2]).unwrap();
    let resumed = collect(&old, &cfg, 3, 9, &mut |_| {}).unwrap();
    assert_eq!(
        (resumed.collected_episodes, resumed.recollected_episodes),
        (2, 1)
    );
    assert!(files(&fresh) == files(&old), "the upgraded dataset differs");
}

#[test]
fn resuming_with_other_arguments_is_refused() {
    let cfg = small_config(10);
    let dir = scratch_dir("collect-mismatch");
    collect(&dir, &cfg, 2, 1, &mut |_| {}).unwrap();
    let other_seed = collect(&dir, &cfg, 2, 2, &mut |_| {}).unwrap_err();
    assert!(
        matches!(other_seed, CollectError::Mismatch { .. }),
        "{other_seed}"
    );
    let mut other_cfg = cfg.clone();
    other_cfg.teleop.miss_probability = 0.5;
    let other_config = collect(&dir, &other_cfg, 2, 1, &mut |_| {}).unwrap_err();
    assert!(
        other_config.to_string().contains("configuration"),
        "{other_config}"
    );
    let fewer = collect(&dir, &cfg, 1, 1, &mut |_| {}).unwrap_err();
    assert!(fewer.to_string().contains("more than the 1"), "{fewer}");
}

fn play(kind: SceneKind, teleop: TeleopConfig, frames: usize, seed: u64) -> Episode {
    let cfg = CollectConfig {
        teleop,
        ..small_config(frames)
    };
    let mut env = Env::new(cfg.env_config(kind)).unwrap();
    record_episode(&mut env, &cfg.teleop, frames, 0, seed)
        .unwrap()
        .0
}

fn events(episode: &Episode) -> &[TeleopEvent] {
    &episode.ground_truth.as_ref().unwrap().events
}

/// Every logged close happened where the recorded gripper command switches to closed.
fn assert_closes_match_the_recording(episode: &Episode) {
    for event in events(episode) {
        let frame = match event {
            TeleopEvent::GraspAttempt { frame, .. } | TeleopEvent::FreeSpaceClose { frame } => {
                *frame
            }
            TeleopEvent::Drop { .. } => continue,
        };
        assert!(frame > 0, "{event:?}");
        let command = |t: usize| episode.frames[t].action_abs[6];
        assert_eq!(
            (command(frame - 1), command(frame)),
            (1.0, -1.0),
            "{event:?}"
        );
    }
}

#[test]
fn the_teleoperator_grasps_holds_and_closes_in_free_space() {
    let teleop = TeleopConfig {
        free_space_close_probability: 0.3,
        wander_probability: 0.0,
        miss_probability: 0.0,
        ..TeleopConfig::default()
    };
    let episode = play(SceneKind::Tabletop, teleop, 450, 3);
    let log = events(&episode);
    let held = |h: bool| {
        log.iter()
            .filter(|e| matches!(e, TeleopEvent::GraspAttempt { held, .. } if *held == h))
            .count()
    };
    assert!(held(true) >= 1, "{log:?}");
    assert!(
        log.iter()
            .any(|e| matches!(e, TeleopEvent::FreeSpaceClose { .. })),
        "{log:?}"
    );
    assert_closes_match_the_recording(&episode);
    // A held object rises with the hand: its ground-truth pose leaves the table.
    let gt = episode.ground_truth.as_ref().unwrap();
    let objects = gt.object_names.len();
    assert!(
        (0..episode.len())
            .any(|t| (0..objects).any(|i| gt.object_in_grip[t * objects + i]
                && gt.object_poses[t * objects + i][2] > 0.05)),
        "no object was ever lifted 5 cm"
    );

    let clumsy = TeleopConfig {
        miss_probability: 1.0,
        free_space_close_probability: 0.0,
        wander_probability: 0.0,
        ..TeleopConfig::default()
    };
    let missed = play(SceneKind::Tabletop, clumsy, 300, 3);
    assert!(
        events(&missed)
            .iter()
            .any(|e| matches!(e, TeleopEvent::GraspAttempt { held: false, .. })),
        "{:?}",
        events(&missed)
    );
}

#[test]
fn the_teleoperator_opens_the_drawer_by_its_handle() {
    let teleop = TeleopConfig {
        drawer_probability: 1.0,
        free_space_close_probability: 0.0,
        wander_probability: 0.0,
        miss_probability: 0.0,
        ..TeleopConfig::default()
    };
    let episode = play(SceneKind::Drawer, teleop, 240, 1);
    let log = events(&episode);
    assert!(
        log.iter().any(
            |e| matches!(e, TeleopEvent::GraspAttempt { target, held: true, .. }
            if target == "drawer")
        ),
        "{log:?}"
    );
    let opening = &episode.ground_truth.as_ref().unwrap().drawer_opening;
    let travel = opening.iter().cloned().fold(0.0, f64::max) - opening[0];
    assert!(travel > 0.05, "the drawer moved {travel} m");
    assert_closes_match_the_recording(&episode);
}

#[test]
fn a_collected_episode_reads_back_with_its_ground_truth() {
    let dir = scratch_dir("collect-read");
    let cfg = CollectConfig {
        scenes: Scenes::Drawer,
        ..small_config(20)
    };
    let summary = collect(&dir, &cfg, 1, 9, &mut |_| {}).unwrap();
    assert_eq!((summary.episodes, summary.frames), (1, 20));
    assert!(summary.interactions.contains_key("drawer"));
    let dataset = Dataset::open(&dir).unwrap();
    let episode = dataset.episode(0).unwrap();
    let gt = dataset.ground_truth(0).unwrap();
    let cams = &dataset.manifest().cameras;
    assert_eq!(
        episode.static_cam.rgb.len(),
        20 * cams.static_camera.width * cams.static_camera.height * 3
    );
    assert_eq!(gt.drawer_opening.len(), 20);
    assert!(gt.seg_names.iter().any(|(_, n)| n == "drawer_handle"));
    // The handle is visible in the static camera.
    let handle = gt
        .seg_names
        .iter()
        .find(|(_, n)| n == "drawer_handle")
        .unwrap()
        .0;
    assert!(gt.static_seg.contains(&handle));
    assert!(dir.join(ground_truth_file(0)).is_file());
}
