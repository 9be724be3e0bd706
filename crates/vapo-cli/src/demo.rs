//! `vapo demo`: the pipeline end to end on small built-in defaults.
//!
//! Stage 1 (simulator): a ground-truth oracle lifts each seen object once and opens the
//! drawer, checking that the physics holds real grasps. Later stages join as they land.

use crate::output::report;
use anyhow::{Context, Result};
use clap::Args;
use serde_json::json;
use std::path::PathBuf;
use vapo_sim::env::{Env, EnvConfig, TaskKind};
use vapo_sim::scene::SceneKind;
use vapo_sim::{objects, oracle};

#[derive(Args)]
pub struct DemoArgs {
    /// Where the demo writes its files.
    #[arg(long, default_value = "out/demo")]
    out: PathBuf,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long)]
    json: bool,
}

pub fn run(args: DemoArgs) -> Result<()> {
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let seen = objects::select("seen")?;
    let mut env = Env::new(EnvConfig {
        task: TaskKind::Lift,
        ..Default::default()
    })?;
    let mut lifted = serde_json::Map::new();
    for (i, target) in seen.iter().enumerate() {
        let outcome = oracle::lift(&mut env, args.seed + i as u64, target, &[])?;
        lifted.insert(target.name.clone(), json!(outcome.success));
    }
    let mut drawer_cfg = EnvConfig {
        task: TaskKind::Drawer,
        ..Default::default()
    };
    drawer_cfg.scene.kind = SceneKind::Drawer;
    let mut drawer_env = Env::new(drawer_cfg)?;
    let drawer = oracle::open_drawer(&mut drawer_env, args.seed)?;
    let successes = lifted
        .values()
        .filter(|v| v.as_bool() == Some(true))
        .count();
    let summary = json!({
        "oracle_lift_successes": successes,
        "oracle_lift_objects": seen.len(),
        "oracle_lift_per_object": lifted,
        "oracle_drawer_opened": drawer.success,
    });
    let path = args.out.join("summary.json");
    vapo_sim::io::write_atomic(&path, serde_json::to_string_pretty(&summary)?.as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    if !args.json {
        println!("wrote {}", path.display());
    }
    report(args.json, &summary);
    Ok(())
}
