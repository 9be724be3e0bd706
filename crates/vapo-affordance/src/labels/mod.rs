//! Self-supervised affordance labels from play data (paper section III-A).
//!
//! The gripper closing during play marks an interaction. [`events`] finds the closes in the
//! recorded gripper command and keeps those that pass the paper's delta-t check (the width
//! then stays between fully closed and fully open: something is held); [`schedule`] turns the
//! grasp and release points into the interaction-point set over time; [`labeller`] projects
//! those points into each frame of both cameras; [`store`] writes and reads the labelled
//! dataset; [`evaluation`] measures label precision against ground truth, which nothing else
//! here reads; [`viz`] draws Figure 2 style pictures.
//!
//! Where the authors' code deviates from the paper the paper is followed: the delta-t check
//! exists, state is reset per episode, the end of an episode is not a grasp, points behind the
//! camera are rejected, both image axes are bounds-checked and the validation split holds at
//! least one episode.

pub mod config;
mod error;
pub mod evaluation;
pub mod events;
pub mod labeller;
pub mod recording;
pub mod schedule;
pub mod store;
pub mod viz;

#[cfg(test)]
mod tests;

pub use config::{DepthCheck, GraspCheck, LabelConfig, Visibility};
pub use error::LabelError;
pub use events::{detect_events, Close, Events, Interaction, Release, Verdict};
pub use labeller::{label_episode, CameraLabels, DroppedPoints, EpisodeLabels};
pub use recording::Recording;
pub use store::{
    episode_path, read_episode, read_manifest, read_split, split_episodes, CameraInfo,
    EpisodeEntry, EpisodeFile, LabelManifest, Split, MANIFEST_FILE,
};

use crate::camera::Camera;
use evaluation::{count_against_truth, GroundTruthCount};
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;
use std::path::Path;
use std::time::Instant;
use vapo_play::episode::Episode;
use vapo_play::format::FormatError;
use vapo_play::reader::Dataset;

/// Figures of one labelling run (`vapo label --json`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LabelSummary {
    pub episodes: usize,
    pub training_episodes: usize,
    pub validation_episodes: usize,
    /// Recorded frames read.
    pub frames: usize,
    pub static_frames: usize,
    pub gripper_frames: usize,
    pub static_centres: usize,
    pub gripper_centres: usize,
    /// Scheduled points that got no centre, by reason.
    pub static_points_dropped: DroppedPoints,
    pub gripper_points_dropped: DroppedPoints,
    /// Closes kept as grasps and closes rejected by the delta-t check.
    pub events_accepted: usize,
    pub events_rejected: usize,
    /// Fraction of centres on an object or the drawer handle in the ground-truth segmentation
    /// (evaluation only); None without ground truth or without centres.
    pub label_precision_static: Option<f64>,
    pub label_precision_gripper: Option<f64>,
    /// Fraction of the graspable parts in view (at least `evaluation::VISIBLE_PIXELS`
    /// pixels) of the labelled frames that carry a centre (evaluation only): objects the
    /// teleoperator never touches, or holds, lower it, and a model that finds every object
    /// is scored against it. None without ground truth or with nothing in view.
    pub label_coverage_static: Option<f64>,
    pub label_coverage_gripper: Option<f64>,
    /// Recorded frames labelled per second, reading and writing included.
    pub frames_per_s: f64,
}

/// Where a labelling run stands, reported after each episode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LabelProgress {
    pub episodes_done: usize,
    pub frames_done: usize,
}

/// Labels `episodes` into `out_dir` (see [`store`]) and returns the run's figures.
///
/// Episodes are labelled one at a time, each from its own recording only. Ground truth, when
/// an episode has it, is read afterwards to measure label precision and coverage and nothing
/// else. The split is chosen once all episodes are labelled; `split.json` is written last.
pub fn label_dataset<I, E>(
    episodes: I,
    out_dir: &Path,
    cfg: &LabelConfig,
    progress: &mut dyn FnMut(LabelProgress),
) -> Result<LabelSummary, LabelError>
where
    I: IntoIterator<Item = Result<Episode, E>>,
    E: Into<Box<dyn std::error::Error + Send + Sync>>,
{
    label_into(episodes, out_dir, cfg, None, progress)
}

/// [`label_dataset`], recording `play_sha256` (the play data's source, see
/// [`play_source_sha256`]): labels of other play data in `out_dir` are refused, not replaced.
fn label_into<I, E>(
    episodes: I,
    out_dir: &Path,
    cfg: &LabelConfig,
    play_sha256: Option<String>,
    progress: &mut dyn FnMut(LabelProgress),
) -> Result<LabelSummary, LabelError>
where
    I: IntoIterator<Item = Result<Episode, E>>,
    E: Into<Box<dyn std::error::Error + Send + Sync>>,
{
    cfg.validate()?;
    let start = Instant::now();
    let refuse = |reason: String| LabelError::Output {
        path: out_dir.to_path_buf(),
        reason,
    };
    vapo_io::artifact::check_output(
        out_dir,
        vapo_io::artifact::Artifact::Labels,
        // `vapo label --viz` draws its pictures into `viz`.
        &[Camera::Static.name(), Camera::Gripper.name(), "viz"],
    )
    .map_err(refuse)?;
    let _lock = vapo_io::lock::DirLock::acquire(out_dir)?;
    if out_dir.join(MANIFEST_FILE).is_file() {
        let existing = read_manifest(out_dir)?;
        if let (Some(was), Some(now)) = (&existing.play_sha256, &play_sha256) {
            if was != now {
                return Err(refuse(format!(
                    "holds the labels of other play data (recorded from a source with \
                     SHA-256 {was}, this play data's is {now}): choose another folder"
                )));
            }
        }
    }
    store::begin_dataset(out_dir)?;
    let mut entries = Vec::new();
    let mut seen = BTreeSet::new();
    let mut image_sizes: Option<[(usize, usize); 2]> = None;
    let mut truth_counts = [GroundTruthCount::default(); 2];
    let mut summary = LabelSummary::default();
    for episode in episodes {
        let episode = episode.map_err(|e| LabelError::PlayData(e.into()))?;
        if !seen.insert(episode.index) {
            return Err(LabelError::Episode {
                episode: episode.index,
                field: "index".into(),
                reason: "appears twice in the play data".into(),
            });
        }
        let labels = label_episode(&Recording::new(&episode)?, cfg);

        let sizes = Camera::BOTH.map(|kind| {
            let camera = labels.camera(kind);
            (camera.height, camera.width)
        });
        if image_sizes.is_some_and(|first| first != sizes) {
            return Err(LabelError::Episode {
                episode: episode.index,
                field: "static_cam/gripper_cam".into(),
                reason: format!(
                    "image sizes {sizes:?} differ from earlier episodes' {image_sizes:?}"
                ),
            });
        }
        image_sizes = Some(sizes);

        for kind in Camera::BOTH {
            let path = store::episode_path(out_dir, kind, episode.index);
            store::write_camera_labels(&path, labels.camera(kind))?;
        }
        if let Some(truth) = &episode.ground_truth {
            for (slot, kind, seg) in [
                (0, Camera::Static, &truth.static_seg),
                (1, Camera::Gripper, &truth.gripper_seg),
            ] {
                truth_counts[slot].add(count_against_truth(
                    labels.camera(kind),
                    seg,
                    episode.frames.len(),
                    episode.index,
                    &format!("ground_truth.{kind}_seg"),
                )?);
            }
        }

        let (s, g) = (&labels.static_labels, &labels.gripper_labels);
        summary.episodes += 1;
        summary.frames += episode.frames.len();
        summary.static_frames += s.len();
        summary.gripper_frames += g.len();
        summary.static_centres += s.centre_count();
        summary.gripper_centres += g.centre_count();
        summary.static_points_dropped.add(&s.dropped);
        summary.gripper_points_dropped.add(&g.dropped);
        summary.events_accepted += labels.events.accepted();
        summary.events_rejected += labels.events.rejected();
        entries.push(EpisodeEntry {
            index: episode.index,
            static_frames: s.len(),
            gripper_frames: g.len(),
        });
        progress(LabelProgress {
            episodes_done: summary.episodes,
            frames_done: summary.frames,
        });
    }

    let indices: Vec<usize> = entries.iter().map(|e| e.index).collect();
    let (training, validation) = split_episodes(&indices, cfg.validation_fraction, cfg.split_seed)?;
    store::remove_other_episodes(out_dir, &indices)?;
    let [(static_h, static_w), (gripper_h, gripper_w)] =
        image_sizes.expect("at least two episodes were labelled");
    summary.training_episodes = training.len();
    summary.validation_episodes = validation.len();
    store::write_manifest(
        out_dir,
        &LabelManifest {
            format: store::FORMAT_NAME.into(),
            version: store::FORMAT_VERSION,
            static_camera: CameraInfo {
                height: static_h,
                width: static_w,
                radius_px: cfg.static_radius_px,
            },
            gripper_camera: CameraInfo {
                height: gripper_h,
                width: gripper_w,
                radius_px: cfg.gripper_radius_px,
            },
            training,
            validation,
            episodes: entries,
            config: cfg.clone(),
            play_sha256,
        },
    )?;
    summary.label_precision_static = truth_counts[0].precision();
    summary.label_precision_gripper = truth_counts[1].precision();
    summary.label_coverage_static = truth_counts[0].coverage();
    summary.label_coverage_gripper = truth_counts[1].coverage();
    summary.frames_per_s = summary.frames as f64 / start.elapsed().as_secs_f64().max(1e-9);
    Ok(summary)
}

/// Labels a play-data folder written by `vapo collect` or `vapo import` into `out_dir`.
///
/// Ground truth, where the dataset has it (simulated data), is attached to each episode for
/// the precision figures only; [`label_dataset`] keeps it away from the labeller.
pub fn label_play_data(
    play: &Dataset,
    out_dir: &Path,
    cfg: &LabelConfig,
    progress: &mut dyn FnMut(LabelProgress),
) -> Result<LabelSummary, LabelError> {
    let episodes = (0..play.len()).map(|i| {
        let mut episode = play.episode(i)?;
        if play.manifest().episodes[i].ground_truth.is_some() {
            episode.ground_truth = Some(play.ground_truth(i)?);
        }
        Ok::<_, FormatError>(episode)
    });
    label_into(
        episodes,
        out_dir,
        cfg,
        Some(play_source_sha256(play)),
        progress,
    )
}

/// SHA-256 of what `play` was recorded from: its manifest without the episode list, so that
/// a collection continued to more episodes stays the same source and another recording
/// (other settings, seed, cameras or import) does not.
fn play_source_sha256(play: &Dataset) -> String {
    let source = vapo_play::format::Manifest {
        episodes: Vec::new(),
        ..play.manifest().clone()
    };
    vapo_io::io::sha256_hex(&serde_json::to_vec(&source).expect("a manifest serialises"))
}
