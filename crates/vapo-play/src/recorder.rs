//! The recorder and `collect`: the scripted teleoperator plays in the env while every 30 Hz frame
//! is recorded as a real robot would record it, with the ground truth kept apart; episodes are
//! written one by one, and an interrupted collection resumes where it stopped.
//!
//! Episode `e` of a collection with seed `s` depends on `(s, e)` and the configuration only,
//! so a resumed or extended collection is byte-identical to an uninterrupted one, and an
//! episode found damaged on disk (its files not those the manifest's checksums record) is
//! collected again to the same bytes.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use vapo_io::artifact::{check_output, Artifact};
use vapo_io::lock::{DirLock, LockError};
use vapo_sim::control::Action;
use vapo_sim::env::{Env, EnvConfig, EnvError, Obs, TaskKind};
use vapo_sim::math::quat_xyzw;
use vapo_sim::render::Frame;
use vapo_sim::scene::SceneKind;
use vapo_sim::world::{seg, World};

use crate::episode::{
    absolute_action, frame_time, relative_action, Calibration, CameraFrames, Episode, FrameState,
    GroundTruth, TeleopEvent, FPS,
};
use crate::format::{
    create_dataset_dirs, episode_file, ground_truth_file, ground_truth_info_file,
    remove_stale_temporaries, to_json_bytes, write_episode_files, write_manifest, Cameras,
    Compression, EpisodeEntry, FormatError, GroundTruthInfo, Manifest, EPISODES_DIR, FORMAT_NAME,
    FORMAT_VERSION, GROUND_TRUTH_DIR, MANIFEST_FILE,
};
use crate::reader::{read_episode, read_ground_truth, read_manifest};
use crate::teleop::{PlayArea, Teleop, TeleopConfig, DRAWER_TARGET};

/// Which scenes a collection plays in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Scenes {
    Tabletop,
    Drawer,
    /// Each episode is a drawer scene with probability `drawer_fraction`, else a tabletop.
    Mixed,
}

vapo_io::named_by_serde!(Scenes, "scene");

/// Everything that shapes a collected dataset except the seed and the number of episodes
/// (so a dataset can be extended). Stored verbatim in the manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CollectConfig {
    /// The env. Collection always plays the `play` task with both cameras rendered and
    /// `scene.kind` set per episode from `scenes`.
    pub env: EnvConfig,
    pub teleop: TeleopConfig,
    pub scenes: Scenes,
    pub drawer_fraction: f64,
    pub frames_per_episode: usize,
    pub compression: Compression,
}

impl Default for CollectConfig {
    fn default() -> Self {
        // Collection records segmentation as ground truth (`env_config` turns it on either
        // way); the default says so, so the manifest shows it.
        let mut env = EnvConfig::default();
        env.render.renderer.outputs.seg = true;
        CollectConfig {
            env,
            teleop: TeleopConfig::default(),
            scenes: Scenes::Tabletop,
            drawer_fraction: 0.4,
            frames_per_episode: 600,
            compression: Compression::default(),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum CollectError {
    #[error(transparent)]
    Format(#[from] FormatError),
    #[error("env: {0}")]
    Env(#[from] EnvError),
    #[error("collect config: {0}")]
    Config(String),
    #[error("{path}: {reason}")]
    Mismatch { path: PathBuf, reason: String },
    #[error(transparent)]
    Lock(#[from] LockError),
}

/// The most memory one episode's images may take while it is recorded.
const MAX_EPISODE_BYTES: usize = 8 << 30;

/// Progress after each episode.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CollectProgress {
    /// Episodes done (written or found complete), of `episodes`.
    pub done: usize,
    pub episodes: usize,
    /// Whether the last episode was found complete on disk rather than collected.
    pub skipped: bool,
    /// Why the last episode, found on disk, was collected again (a file missing, truncated
    /// or not matching its recorded checksum).
    pub recollected: Option<String>,
    pub frames: usize,
}

/// The figures of a collection (the `vapo collect --json` object). Counts cover the whole
/// dataset; `collected_*`, `seconds` and `frames_per_s` only the episodes this run simulated.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CollectSummary {
    pub out: PathBuf,
    pub episodes: usize,
    pub frames: usize,
    pub collected_episodes: usize,
    pub collected_frames: usize,
    /// Of the collected episodes, those found damaged on disk and collected again.
    pub recollected_episodes: usize,
    pub seconds: f64,
    /// Frames per second of simulation, rendering, recording and writing; None when every
    /// episode was already on disk.
    pub frames_per_s: Option<f64>,
    /// Closes of the gripper on an object or the drawer handle.
    pub grasp_attempts: usize,
    /// Attempts that held the target (ground truth).
    pub grasps_held: usize,
    pub drops: usize,
    pub free_space_closes: usize,
    /// Grasp attempts per object of the selection (and "drawer"), zero included.
    pub interactions: BTreeMap<String, usize>,
    /// Objects of the selection the teleoperator never grasps, with the reason: meshes without
    /// a grasp region (they are still placed in the scenes).
    pub skipped_objects: BTreeMap<String, String>,
}

/// The seed of episode `episode` in a collection seeded with `seed`: a function of the two
/// only, so episodes can be produced in any order.
pub fn collection_episode_seed(seed: u64, episode: usize) -> u64 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(episode as u64);
    rng.next_u64()
}

/// Streams of an episode's seed: the scene (the env, whose replacement seeds of crowded
/// layouts use streams 16 and up), the teleoperator, the scene choice.
const TELEOP_STREAM: u64 = 1;
const SCENE_CHOICE_STREAM: u64 = 2;

fn stream(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

impl CollectConfig {
    /// Checks every setting, the env's included, before anything is written.
    pub fn validate(&self) -> Result<(), CollectError> {
        self.teleop
            .validate()
            .map_err(|e| CollectError::Config(e.to_string()))?;
        let rig = self
            .env
            .cameras
            .rig()
            .map_err(|e| CollectError::Config(e.to_string()))?;
        // An episode is held in memory until it is written: RGB, f32 depth and u32
        // segmentation of both cameras.
        let pixels = [rig.static_camera.intrinsics, rig.gripper.intrinsics]
            .iter()
            .map(|i| i.width * i.height)
            .sum::<usize>();
        let bytes_per_frame = pixels * (3 + 4 + 4);
        let max_frames = MAX_EPISODE_BYTES / bytes_per_frame;
        if !(1..=max_frames).contains(&self.frames_per_episode) {
            return Err(CollectError::Config(format!(
                "frames_per_episode must be in 1..={max_frames} (an episode is held in memory \
                 until written: {} MiB per frame with these cameras, at most {} GiB), got {}",
                bytes_per_frame as f64 / (1 << 20) as f64,
                MAX_EPISODE_BYTES >> 30,
                self.frames_per_episode
            )));
        }
        self.env_config(SceneKind::Tabletop).validate()?;
        if !(0.0..=1.0).contains(&self.drawer_fraction) {
            return Err(CollectError::Config(format!(
                "drawer_fraction must be in [0, 1], got {}",
                self.drawer_fraction
            )));
        }
        if self.compression.level > 9 {
            return Err(CollectError::Config(format!(
                "compression.level must be 0..=9, got {}",
                self.compression.level
            )));
        }
        Ok(())
    }

    /// The env config of a scene kind, as collection runs it.
    pub fn env_config(&self, kind: SceneKind) -> EnvConfig {
        let mut env = self.env.clone();
        env.scene.kind = kind;
        env.task = TaskKind::Play;
        env.render.static_camera = true;
        env.render.gripper_camera = true;
        env.render.renderer.outputs.rgb = true;
        env.render.renderer.outputs.depth = true;
        env.render.renderer.outputs.seg = true;
        // One more step than recorded frames: the last action's step ends the episode.
        env.max_steps = self.frames_per_episode;
        env
    }

    fn scene_of(&self, episode_seed: u64) -> SceneKind {
        match self.scenes {
            Scenes::Tabletop => SceneKind::Tabletop,
            Scenes::Drawer => SceneKind::Drawer,
            Scenes::Mixed => {
                let draw = stream(episode_seed, SCENE_CHOICE_STREAM).next_u64();
                if (draw as f64 / u64::MAX as f64) < self.drawer_fraction {
                    SceneKind::Drawer
                } else {
                    SceneKind::Tabletop
                }
            }
        }
    }
}

/// Where the teleoperator puts things down: the scene's object region (beside the cabinet in
/// the drawer scene, as the scene builder places objects).
fn play_area(env: &EnvConfig) -> PlayArea {
    let [x0, x1, y0, y1] = env.scene.region;
    let region = match env.scene.kind {
        SceneKind::Tabletop => [x0, x1, y0, y1],
        SceneKind::Drawer => [x0, x1, y0, y1.min(env.scene.cabinet[1] - 0.2)],
    };
    // Keep put-downs a little inside the region edge.
    let margin = 0.03;
    PlayArea {
        region: [
            region[0] + margin,
            region[1] - margin,
            region[2] + margin,
            region[3] - margin,
        ],
    }
}

/// One env per scene kind, built on first use.
struct Envs {
    cfg: CollectConfig,
    tabletop: Option<Env>,
    drawer: Option<Env>,
}

impl Envs {
    fn get(&mut self, kind: SceneKind) -> Result<&mut Env, CollectError> {
        let slot = match kind {
            SceneKind::Tabletop => &mut self.tabletop,
            SceneKind::Drawer => &mut self.drawer,
        };
        if slot.is_none() {
            *slot = Some(Env::new(self.cfg.env_config(kind))?);
        }
        Ok(slot.as_mut().expect("just built"))
    }
}

/// Segment names of a world's segmentation ids.
fn segment_names(world: &World) -> Vec<(u32, String)> {
    let mut names = vec![
        (seg::BACKGROUND, "background".to_string()),
        (seg::TABLE, "table".to_string()),
        (seg::ROBOT, "robot".to_string()),
        (seg::FINGERS, "fingers".to_string()),
    ];
    if world.drawer().is_some() {
        names.extend([
            (seg::CABINET, "cabinet".to_string()),
            (seg::DRAWER, "drawer".to_string()),
            (seg::DRAWER_HANDLE, "drawer_handle".to_string()),
        ]);
    }
    names.extend(
        world
            .objects()
            .iter()
            .map(|o| (o.seg_id, o.spec.name.clone())),
    );
    names
}

fn camera_image<'a>(frame: &'a Option<Frame>, which: &str) -> Result<&'a Frame, CollectError> {
    frame
        .as_ref()
        .ok_or_else(|| CollectError::Config(format!("the env rendered no {which} image")))
}

fn append_images(
    frames: &mut CameraFrames,
    seg_out: &mut Vec<u32>,
    image: &Frame,
) -> Result<(), CollectError> {
    if (image.width, image.height) != (frames.width, frames.height) {
        return Err(CollectError::Config(format!(
            "a rendered image is {}x{}, the calibration says {}x{}",
            image.width, image.height, frames.width, frames.height
        )));
    }
    frames.rgb.extend_from_slice(&image.rgb);
    frames.depth.extend_from_slice(&image.depth);
    seg_out.extend_from_slice(&image.seg);
    Ok(())
}

/// Appends frame `t`: the observation, the action the teleoperator sent and the ground truth.
fn record_frame(
    episode: &mut Episode,
    obs: &Obs,
    world: &World,
    action: &Action,
    t: usize,
) -> Result<(), CollectError> {
    let gt = episode
        .ground_truth
        .as_mut()
        .expect("recorded with ground truth");
    append_images(
        &mut episode.static_cam,
        &mut gt.static_seg,
        camera_image(&obs.images.static_cam, "static")?,
    )?;
    append_images(
        &mut episode.gripper_cam,
        &mut gt.gripper_seg,
        camera_image(&obs.images.gripper_cam, "gripper")?,
    )?;
    let Action::Absolute { tcp, close_gripper } = action else {
        unreachable!("the teleoperator sends absolute actions")
    };
    let robot = &obs.robot;
    let action_abs = absolute_action(tcp, *close_gripper);
    episode.frames.push(FrameState {
        frame_index: t,
        time: frame_time(t),
        robot: robot.clone(),
        action_abs,
        action_rel: relative_action(&robot.tcp_pos, &robot.tcp_euler, &action_abs),
    });
    for i in 0..world.objects().len() {
        let pose = world.object_pose(i);
        let p = pose.translation.vector;
        let q = quat_xyzw(&pose.rotation);
        gt.object_poses
            .push([p.x, p.y, p.z, q[0], q[1], q[2], q[3]]);
        gt.object_in_grip.push(world.object_in_grip(i));
    }
    if world.drawer().is_some() {
        gt.drawer_opening.push(world.drawer_opening());
    }
    Ok(())
}

/// Plays and records one episode of `frames` frames in `env` from `seed`; returns it with the
/// seed its scene was built from ([`Env::scene_seed`]: a layout with no room is replaced).
pub fn record_episode(
    env: &mut Env,
    teleop: &TeleopConfig,
    frames: usize,
    index: usize,
    seed: u64,
) -> Result<(Episode, u64), CollectError> {
    let mut obs = env.reset(seed)?;
    let seed = env.scene_seed().expect("reset builds a scene");
    let rig = env.camera_rig().clone();
    let area = play_area(env.config());
    let world = env.world().expect("reset builds a world");
    let mut player = Teleop::new(teleop.clone(), area, world, stream(seed, TELEOP_STREAM));
    let static_cal = Calibration::of_static_camera(&rig.static_camera);
    let gripper_cal = Calibration::of_gripper_mount(&rig.gripper);
    let mut episode = Episode {
        index,
        static_cam: CameraFrames::new(static_cal.width, static_cal.height),
        gripper_cam: CameraFrames::new(gripper_cal.width, gripper_cal.height),
        static_calibration: Some(static_cal),
        gripper_calibration: Some(gripper_cal),
        frames: Vec::with_capacity(frames),
        ground_truth: Some(GroundTruth {
            seg_names: segment_names(world),
            object_names: world
                .objects()
                .iter()
                .map(|o| o.spec.name.clone())
                .collect(),
            ..GroundTruth::default()
        }),
    };
    for t in 0..frames {
        let world = env.world().expect("reset builds a world");
        let action = player.act(world, t);
        record_frame(&mut episode, &obs, world, &action, t)?;
        obs = env.step(&action)?.obs;
    }
    episode.ground_truth.as_mut().expect("set above").events = player.into_events();
    Ok((episode, seed))
}

/// Counts over teleoperator logs.
#[derive(Clone, Debug, Default, PartialEq)]
struct Tally {
    grasp_attempts: usize,
    grasps_held: usize,
    drops: usize,
    free_space_closes: usize,
    interactions: BTreeMap<String, usize>,
}

impl Tally {
    fn add(&mut self, events: &[TeleopEvent]) {
        for event in events {
            match event {
                TeleopEvent::GraspAttempt { target, held, .. } => {
                    self.grasp_attempts += 1;
                    self.grasps_held += usize::from(*held);
                    *self.interactions.entry(target.clone()).or_default() += 1;
                }
                TeleopEvent::Drop { .. } => self.drops += 1,
                TeleopEvent::FreeSpaceClose { .. } => self.free_space_closes += 1,
            }
        }
    }
}

/// What a resumed collection finds of an episode.
enum OnDisk {
    /// Its files are those recorded (or, unrecorded, read back whole): its entry and log.
    Complete(EpisodeEntry, GroundTruthInfo),
    /// Never finished: its episode npz (written last) is absent and the manifest lacks it.
    Absent,
    /// Present but damaged: why.
    Damaged(String),
}

/// Checks episode `index` in `dir` against `recorded`, its entry in the existing manifest. An
/// entry with checksums is checked against them; an episode without (a format version 1
/// dataset, or one written just before a crash, ahead of the manifest) is read back whole
/// and its checksums computed.
fn episode_on_disk(
    dir: &Path,
    index: usize,
    recorded: Option<&EpisodeEntry>,
    cameras: &Cameras,
) -> OnDisk {
    let mut entry = EpisodeEntry {
        index,
        frames: 0,
        file: episode_file(index),
        ground_truth: Some(ground_truth_file(index)),
        seed: None,
        sha256: BTreeMap::new(),
    };
    if recorded.is_none() && !dir.join(&entry.file).is_file() {
        return OnDisk::Absent;
    }
    let info_path = dir.join(ground_truth_info_file(index));
    let recorded = recorded.map(|r| r.sha256.clone()).unwrap_or_default();
    let check = |entry: &mut EpisodeEntry| -> Result<GroundTruthInfo, FormatError> {
        let files = entry.files();
        let mut contents = BTreeMap::new();
        for file in &files {
            let path = dir.join(file);
            let bytes = std::fs::read(&path).map_err(|e| FormatError::io(&path, e))?;
            if let Some(expected) = recorded.get(file) {
                let record = dir.join(MANIFEST_FILE);
                vapo_io::io::check_sha256(&bytes, expected, &record.to_string_lossy())
                    .map_err(|source| FormatError::Checksum { path, source })?;
            }
            contents.insert(file.clone(), bytes);
        }
        let info: GroundTruthInfo =
            serde_json::from_slice(&contents[&files[2]]).map_err(|source| FormatError::Json {
                path: info_path.clone(),
                source,
            })?;
        if recorded.is_empty() {
            read_episode(&dir.join(&files[0]), cameras, Some(info.frames), index)?;
            read_ground_truth(
                &dir.join(&files[1]),
                &info_path,
                cameras,
                info.frames,
                index,
            )?;
        }
        entry.frames = info.frames;
        entry.seed = info.seed;
        entry.sha256 = contents
            .iter()
            .map(|(file, bytes)| (file.clone(), vapo_io::io::sha256_hex(bytes)))
            .collect();
        Ok(info)
    };
    match check(&mut entry) {
        Ok(info) => OnDisk::Complete(entry, info),
        Err(error) => OnDisk::Damaged(error.to_string()),
    }
}

/// Checks that an existing manifest in `dir` came from the same seed, config and cameras, and
/// holds no more episodes than asked for; returns its episode entries.
fn check_resumable(
    dir: &Path,
    fresh: &Manifest,
    requested: usize,
) -> Result<Vec<EpisodeEntry>, CollectError> {
    let path = dir.join(MANIFEST_FILE);
    if !path.is_file() {
        return Ok(Vec::new());
    }
    let existing = read_manifest(&path)?;
    // Compare as read back: JSON float parsing may differ from the value in the last bit.
    let fresh: Manifest =
        serde_json::from_slice(&to_json_bytes(&path, fresh)?).map_err(|source| {
            FormatError::Json {
                path: path.clone(),
                source,
            }
        })?;
    let mismatch = |reason: String| CollectError::Mismatch {
        path: path.clone(),
        reason,
    };
    if existing.seed != fresh.seed {
        let seed = |s: Option<u64>| s.map_or("no seed (imported data)".into(), |s| s.to_string());
        return Err(mismatch(format!(
            "was collected with seed {}, not {}: use another --out",
            seed(existing.seed),
            seed(fresh.seed)
        )));
    }
    if existing.config != fresh.config || existing.scene != fresh.scene {
        return Err(mismatch(
            "was collected with another configuration: use another --out".into(),
        ));
    }
    if existing.cameras != fresh.cameras {
        return Err(mismatch("was collected with other cameras".into()));
    }
    if existing.episodes.len() > requested {
        return Err(mismatch(format!(
            "already holds {} episodes, more than the {requested} asked for",
            existing.episodes.len(),
        )));
    }
    Ok(existing.episodes)
}

/// Collects `episodes` episodes seeded by `seed` into `out`, skipping episodes already complete
/// there (a restarted collection continues; the result is the same as an uninterrupted run).
/// `progress` is called after every episode.
pub fn collect(
    out: &Path,
    cfg: &CollectConfig,
    episodes: usize,
    seed: u64,
    progress: &mut dyn FnMut(&CollectProgress),
) -> Result<CollectSummary, CollectError> {
    cfg.validate()?;
    check_output(out, Artifact::Play, &[EPISODES_DIR, GROUND_TRUTH_DIR]).map_err(|reason| {
        CollectError::Mismatch {
            path: out.to_path_buf(),
            reason,
        }
    })?;
    let _lock = DirLock::acquire(out)?;
    let mut envs = Envs {
        cfg: cfg.clone(),
        tabletop: None,
        drawer: None,
    };
    let first_kind = match cfg.scenes {
        Scenes::Drawer => SceneKind::Drawer,
        Scenes::Tabletop | Scenes::Mixed => SceneKind::Tabletop,
    };
    let probe = envs.get(first_kind)?;
    let rig = probe.camera_rig().clone();
    let pool: Vec<String> = probe.object_pool().iter().map(|o| o.name.clone()).collect();
    let skipped_objects: BTreeMap<String, String> = probe
        .object_pool()
        .iter()
        .filter_map(|o| o.ungraspable_reason().map(|r| (o.name.clone(), r)))
        .collect();
    let cameras = Cameras {
        static_camera: Calibration::of_static_camera(&rig.static_camera),
        gripper: Calibration::of_gripper_mount(&rig.gripper),
    };
    let config = serde_json::to_value(cfg).map_err(|e| CollectError::Config(e.to_string()))?;
    // The manifest must say exactly what ran (JSON turns a non-finite number into null).
    if serde_json::from_value::<CollectConfig>(config.clone())
        .ok()
        .as_ref()
        != Some(cfg)
    {
        return Err(CollectError::Config(
            "the configuration does not survive its JSON record exactly (a non-finite number?)"
                .into(),
        ));
    }
    let mut manifest = Manifest {
        format: FORMAT_NAME.into(),
        format_version: FORMAT_VERSION,
        fps: FPS,
        source: "simulation".into(),
        cameras,
        scene: serde_json::json!({
            "scenes": cfg.scenes,
            "objects": cfg.env.scene.objects,
            "object_pool": pool,
            "objects_per_scene": cfg.env.scene.n_objects,
        }),
        seed: Some(seed),
        config,
        episodes: Vec::new(),
    };
    let recorded = check_resumable(out, &manifest, episodes)?;
    create_dataset_dirs(out)?;
    for sub in [EPISODES_DIR, GROUND_TRUTH_DIR] {
        remove_stale_temporaries(&out.join(sub))?;
    }
    remove_stale_temporaries(out)?;

    let mut tally = Tally::default();
    for name in &pool {
        tally.interactions.insert(name.clone(), 0);
    }
    if cfg.scenes != Scenes::Tabletop {
        tally.interactions.insert(DRAWER_TARGET.into(), 0);
    }
    let (mut collected_episodes, mut collected_frames, mut recollected_episodes) = (0, 0, 0);
    let mut busy_seconds = 0.0;
    for index in 0..episodes {
        let seed_e = collection_episode_seed(seed, index);
        let (complete, recollected) =
            match episode_on_disk(out, index, recorded.get(index), &manifest.cameras) {
                OnDisk::Complete(entry, info) => (Some((entry, info)), None),
                OnDisk::Absent => (None, None),
                OnDisk::Damaged(reason) => (None, Some(reason)),
            };
        recollected_episodes += usize::from(recollected.is_some());
        let (entry, skipped) = match complete {
            Some((entry, info)) => {
                tally.add(&info.events);
                (entry, true)
            }
            None => {
                let began = Instant::now();
                let env = envs.get(cfg.scene_of(seed_e))?;
                let (episode, scene_seed) =
                    record_episode(env, &cfg.teleop, cfg.frames_per_episode, index, seed_e)?;
                tally.add(&episode.ground_truth.as_ref().expect("recorded").events);
                let entry = write_episode_files(out, &episode, Some(scene_seed), cfg.compression)?;
                busy_seconds += began.elapsed().as_secs_f64();
                collected_episodes += 1;
                collected_frames += entry.frames;
                (entry, false)
            }
        };
        manifest.episodes.push(entry);
        write_manifest(out, &manifest)?;
        progress(&CollectProgress {
            done: index + 1,
            episodes,
            skipped,
            recollected,
            frames: manifest.episodes.iter().map(|e| e.frames).sum(),
        });
    }
    if episodes == 0 {
        write_manifest(out, &manifest)?;
    }
    Ok(CollectSummary {
        out: out.to_path_buf(),
        episodes: manifest.episodes.len(),
        frames: manifest.episodes.iter().map(|e| e.frames).sum(),
        collected_episodes,
        collected_frames,
        recollected_episodes,
        seconds: busy_seconds,
        frames_per_s: (collected_frames > 0).then(|| collected_frames as f64 / busy_seconds),
        grasp_attempts: tally.grasp_attempts,
        grasps_held: tally.grasps_held,
        drops: tally.drops,
        free_space_closes: tally.free_space_closes,
        interactions: tally.interactions,
        skipped_objects,
    })
}

/// How fast one deflate level encodes an episode (recorded part and ground truth).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EncodingSpeed {
    pub level: u32,
    pub frames_per_s: f64,
    pub bytes_per_frame: f64,
    pub ground_truth_bytes_per_frame: f64,
}

/// Stage speeds of collection on one tabletop episode, for `vapo bench play`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CollectBench {
    pub frames: usize,
    /// Teleoperation, physics, rendering both cameras and recording, without encoding.
    pub record_frames_per_s: f64,
    pub encodings: Vec<EncodingSpeed>,
}

/// Times recording one episode of `cfg.frames_per_episode` frames, then encoding it at each
/// of `levels`.
pub fn bench_collect(
    cfg: &CollectConfig,
    seed: u64,
    levels: &[u32],
) -> Result<CollectBench, CollectError> {
    cfg.validate()?;
    let mut env = Env::new(cfg.env_config(SceneKind::Tabletop))?;
    let began = Instant::now();
    let (episode, scene_seed) =
        record_episode(&mut env, &cfg.teleop, cfg.frames_per_episode, 0, seed)?;
    let record_seconds = began.elapsed().as_secs_f64();
    let frames = episode.len();
    let path = Path::new("bench.npz");
    let encodings = levels
        .iter()
        .map(|&level| {
            let compression = Compression { level };
            let began = Instant::now();
            let recorded = crate::format::encode_episode(path, &episode, compression)?;
            let (truth, _) =
                crate::format::encode_ground_truth(path, &episode, Some(scene_seed), compression)?;
            Ok(EncodingSpeed {
                level,
                frames_per_s: frames as f64 / began.elapsed().as_secs_f64(),
                bytes_per_frame: recorded.len() as f64 / frames as f64,
                ground_truth_bytes_per_frame: truth.len() as f64 / frames as f64,
            })
        })
        .collect::<Result<Vec<_>, CollectError>>()?;
    Ok(CollectBench {
        frames,
        record_frames_per_s: frames as f64 / record_seconds,
        encodings,
    })
}
