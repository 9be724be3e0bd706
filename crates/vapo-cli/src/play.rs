//! `vapo collect`, `vapo play view` and `vapo import`: play data from the scripted teleoperator
//! or from a real robot.

use crate::config;
use crate::output::{check_outside_data, output_extension, progress, report};
use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use std::path::PathBuf;
use vapo_play::format::Compression;
use vapo_play::reader::Dataset;
use vapo_play::recorder::{collect, CollectConfig, Scenes};

#[derive(Args)]
pub struct CollectArgs {
    /// tabletop, drawer, or mixed (drawer scenes with probability `drawer_fraction`).
    #[arg(long)]
    scene: Option<Scenes>,
    /// Object selection: seen, unseen, all, names, or OBJ paths
    /// (PATH.obj[@SCALE][@grasp=X:Y:Z], docs/objects.md).
    #[arg(long)]
    objects: Option<String>,
    #[arg(long)]
    episodes: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Frames per episode (30 per second).
    #[arg(long)]
    frames: Option<usize>,
    /// The dataset folder; a restart with the same arguments continues an interrupted run.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    config: config::ConfigArgs,
    #[arg(long)]
    json: bool,
}

pub fn run_collect(args: CollectArgs) -> Result<()> {
    let mut cfg: CollectConfig = args.config.load()?;
    if let Some(scenes) = args.scene {
        cfg.scenes = scenes;
    }
    if let Some(objects) = args.objects {
        cfg.env.scene.objects = objects;
    }
    if let Some(frames) = args.frames {
        cfg.frames_per_episode = frames;
    }
    let bar = progress(args.episodes as u64, "collect");
    let summary = collect(&args.out, &cfg, args.episodes, args.seed, &mut |p| {
        if let Some(reason) = &p.recollected {
            bar.suspend(|| {
                eprintln!(
                    "warning: episode {} was damaged ({reason}): collected again",
                    p.done - 1
                )
            });
        }
        bar.set_position(p.done as u64);
    })
    .with_context(|| format!("collecting into {}", args.out.display()))?;
    bar.finish_and_clear();
    report(args.json, &serde_json::to_value(&summary)?);
    Ok(())
}

#[derive(Args)]
pub struct PlayArgs {
    #[command(subcommand)]
    command: PlayCommand,
}

#[derive(Subcommand)]
enum PlayCommand {
    /// Both cameras of a recorded episode with the gripper state, as a GIF (or, with
    /// `--frame`, one frame as a PNG).
    View {
        /// The dataset folder.
        dir: PathBuf,
        #[arg(long, default_value_t = 0)]
        episode: usize,
        #[arg(long)]
        out: PathBuf,
        /// Write only this frame, as a PNG.
        #[arg(long)]
        frame: Option<usize>,
        /// Playback rate (GIF timing allows at most 100).
        #[arg(long, default_value_t = 30.0)]
        fps: f64,
        #[arg(long)]
        json: bool,
    },
}

pub fn run_play(args: PlayArgs) -> Result<()> {
    match args.command {
        PlayCommand::View {
            dir,
            episode,
            out,
            frame,
            fps,
            json,
        } => {
            check_outside_data(&out)?;
            let wanted = if frame.is_some() { "png" } else { "gif" };
            if output_extension(&out, &["gif", "png"])? != wanted {
                bail!(
                    "{}: {} writes a {}; name the output FILE.{wanted}",
                    out.display(),
                    if frame.is_some() {
                        "--frame"
                    } else {
                        "a whole episode"
                    },
                    wanted.to_uppercase()
                );
            }
            let dataset = Dataset::open(&dir)?;
            let recorded = dataset.episode(episode)?;
            match frame {
                Some(t) => vapo_play::view::write_frame_png(&recorded, t, &out)?,
                None => {
                    vapo_play::view::write_episode_gif(&recorded, &out, fps)?;
                }
            }
            report(
                json,
                &serde_json::json!({
                    "out": out,
                    "episode": episode,
                    "frames": recorded.len(),
                }),
            );
            Ok(())
        }
    }
}

#[derive(Args)]
pub struct ImportArgs {
    /// The plain layout: calibration.json and episode folders (see docs/data-format.md).
    input: PathBuf,
    #[arg(long)]
    out: PathBuf,
    /// Deflate level 0 (stored) ..= 9.
    #[arg(long, default_value_t = Compression::default().level)]
    compression_level: u32,
    #[arg(long)]
    json: bool,
}

pub fn run_import(args: ImportArgs) -> Result<()> {
    let bar = progress(0, "import");
    let compression = Compression {
        level: args.compression_level,
    };
    let summary =
        vapo_play::import::import(&args.input, &args.out, compression, &mut |done, total| {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
        })
        .with_context(|| format!("importing {}", args.input.display()))?;
    bar.finish_and_clear();
    report(args.json, &serde_json::to_value(&summary)?);
    Ok(())
}
