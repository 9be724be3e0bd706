//! `vapo render`: camera snapshots (RGB, depth, segmentation, calibration) of a fresh scene,
//! or a video of an oracle episode from both cameras side by side.

use crate::config;
use crate::output::report;
use anyhow::{bail, Context, Result};
use clap::Args;
use serde_json::json;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use vapo_sim::control::ActionMode;
use vapo_sim::env::{Env, EnvConfig, TaskKind};
use vapo_sim::render::{
    depth_to_colormap, iso_to_rows, save_png, seg_to_colors, CameraRig, Frame, GifWriter, Renderer,
    RgbView,
};
use vapo_sim::scene::SceneKind;
use vapo_sim::world::World;
use vapo_sim::{objects, oracle};

#[derive(Args)]
pub struct RenderArgs {
    #[arg(long, default_value = "tabletop")]
    scene: SceneKind,
    #[arg(long, default_value = "seen")]
    objects: String,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Folder for the snapshot PNGs and cameras.json.
    #[arg(long, default_value = "out/render")]
    out: PathBuf,
    /// Run the ground-truth oracle (lift the first object, or open the drawer).
    #[arg(long)]
    oracle: bool,
    /// With --oracle: write the episode from both cameras to this GIF.
    #[arg(long)]
    video: Option<PathBuf>,
    #[command(flatten)]
    config: config::ConfigArgs,
    #[arg(long)]
    json: bool,
}

pub fn run(args: RenderArgs) -> Result<()> {
    let mut cfg: EnvConfig = args.config.load()?;
    cfg.scene.kind = args.scene;
    cfg.scene.objects = args.objects.clone();
    cfg.render.static_camera = true;
    cfg.render.gripper_camera = true;
    // The snapshot shows the ground-truth segmentation too.
    cfg.render.renderer.outputs.seg = true;
    match (&args.video, args.oracle) {
        (Some(video), true) => oracle_video(cfg, &args, video),
        (Some(_), false) => bail!("--video records an oracle episode: add --oracle"),
        (None, _) => snapshot(cfg, &args),
    }
}

fn depth_range(frame: &Frame) -> (f32, f32) {
    let hits = frame
        .depth
        .iter()
        .copied()
        .filter(|d| d.is_finite() && *d > 0.0);
    let (lo, hi) = hits.fold((f32::MAX, 0.0f32), |(lo, hi), d| (lo.min(d), hi.max(d)));
    if lo > hi {
        (0.0, 1.0)
    } else {
        (lo, hi)
    }
}

fn write_frame(dir: &Path, name: &str, frame: &Frame) -> Result<Vec<String>> {
    let (w, h) = (frame.width, frame.height);
    let (lo, hi) = depth_range(frame);
    let depth = depth_to_colormap(&frame.depth, w, h, lo, hi)?;
    let mut written = Vec::new();
    for (kind, rgb) in [
        ("rgb", frame.rgb.clone()),
        ("depth", depth),
        ("seg", seg_to_colors(&frame.seg)),
    ] {
        let path = dir.join(format!("{name}_{kind}.png"));
        save_png(&path, &rgb, w, h).with_context(|| format!("writing {}", path.display()))?;
        written.push(path.display().to_string());
    }
    Ok(written)
}

fn snapshot(cfg: EnvConfig, args: &RenderArgs) -> Result<()> {
    crate::output::check_outside_data(&args.out.join("cameras.json"))?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut env = Env::new(cfg)?;
    let obs = env.reset(args.seed)?;
    let mut files = write_frame(
        &args.out,
        "static",
        obs.images.static_cam.as_ref().expect("static"),
    )?;
    files.extend(write_frame(
        &args.out,
        "gripper",
        obs.images.gripper_cam.as_ref().expect("gripper"),
    )?);
    let rig = env.camera_rig();
    let tcp = obs.robot.tcp_pose();
    let cameras = json!({
        "static": rig.static_camera.calibration(),
        "gripper": rig.gripper_camera(&tcp).calibration(),
        "tcp_T_gripper_cam": iso_to_rows(&rig.gripper.tcp_T_cam),
        "world_T_tcp": iso_to_rows(&tcp),
        "convention": "OpenCV camera frame (x right, y down, z forward); depth = camera z in metres; pixel (row, col) covers [col, col+1) x [row, row+1)",
    });
    let path = args.out.join("cameras.json");
    vapo_io::io::write_atomic(&path, serde_json::to_string_pretty(&cameras)?.as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    files.push(path.display().to_string());
    if !args.json {
        for f in &files {
            println!("wrote {f}");
        }
    }
    report(args.json, &json!({ "files": files }));
    Ok(())
}

/// Renders both cameras of the world and appends them side by side to the GIF.
fn push_views(
    gif: &mut GifWriter,
    renderer: &Renderer,
    rig: &CameraRig,
    world: &World,
) -> Result<()> {
    let items = world.render_items();
    let still = renderer.render(&rig.static_camera, &items);
    let gripper = renderer.render(&rig.gripper_camera(&world.tcp_pose()), &items);
    let panels = [
        RgbView::new(&still.rgb, still.width, still.height)?,
        RgbView::new(&gripper.rgb, gripper.width, gripper.height)?,
    ];
    gif.push_side_by_side(&panels, still.height)?;
    Ok(())
}

fn oracle_video(mut cfg: EnvConfig, args: &RenderArgs, video: &Path) -> Result<()> {
    crate::output::output_extension(video, &["gif"])?;
    crate::output::check_outside_data(video)?;
    // Images are rendered by the observer, at every control step, scripted ones included.
    cfg.render.static_camera = false;
    cfg.render.gripper_camera = false;
    cfg.task = match args.scene {
        SceneKind::Tabletop => TaskKind::Lift,
        SceneKind::Drawer => TaskKind::Drawer,
    };
    cfg.action_mode = Some(ActionMode::Absolute);
    cfg.max_steps = 300;
    if let Some(dir) = video.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut env = Env::new(cfg)?;
    let gif = Arc::new(Mutex::new(GifWriter::new(video, 15.0)?));
    let failure: Arc<Mutex<Option<anyhow::Error>>> = Arc::new(Mutex::new(None));
    let (renderer, rig) = (env.renderer().clone(), env.camera_rig().clone());
    let (gif_in, failure_in) = (gif.clone(), failure.clone());
    let mut frame = 0usize;
    env.set_observer(Some(Box::new(move |world: &World| {
        frame += 1;
        // 30 Hz control, 15 fps video.
        if frame.is_multiple_of(2) {
            let mut gif = gif_in.lock().expect("the observer runs on this thread");
            if let Err(e) = push_views(&mut gif, &renderer, &rig, world) {
                failure_in
                    .lock()
                    .expect("the observer runs on this thread")
                    .get_or_insert(e);
            }
        }
    })));
    let outcome = match args.scene {
        SceneKind::Tabletop => {
            let pool = objects::select(&args.objects)?;
            let target = pool.first().context("empty object selection")?;
            oracle::lift(&mut env, args.seed, target, &pool[1..pool.len().min(5)])?
        }
        SceneKind::Drawer => oracle::open_drawer(&mut env, args.seed)?,
    };
    env.set_observer(None);
    if let Some(e) = failure.lock().expect("observer dropped").take() {
        return Err(e);
    }
    let gif = Arc::try_unwrap(gif)
        .ok()
        .expect("observer dropped")
        .into_inner()
        .expect("observer dropped");
    let frames = gif.frames();
    let path = gif
        .finish()
        .with_context(|| format!("writing {}", video.display()))?;
    if !args.json {
        println!("wrote {} ({frames} frames)", path.display());
    }
    report(
        args.json,
        &json!({ "video": path.display().to_string(), "frames": frames, "success": outcome.success }),
    );
    Ok(())
}
