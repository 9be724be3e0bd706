//! `vapo label`: self-supervised affordance labels from play data (paper section III-A).

use crate::config;
use crate::output::{progress, report};
use anyhow::{Context, Result};
use clap::Args;
use serde_json::json;
use std::path::PathBuf;
use vapo_affordance::labels::{label_play_data, viz, LabelConfig};
use vapo_play::reader::Dataset;

#[derive(Args)]
pub struct LabelArgs {
    /// Play-data folder (from `vapo collect` or `vapo import`).
    #[arg(long)]
    play: PathBuf,
    /// Folder for the labelled dataset (docs/data-format.md, "Labels").
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    config: config::ConfigArgs,
    /// Also write K pictures per camera like the paper's Figure 2 into OUT/viz.
    #[arg(long, value_name = "K")]
    viz: Option<usize>,
    #[arg(long)]
    json: bool,
}

pub fn run(args: LabelArgs) -> Result<()> {
    let cfg: LabelConfig = args.config.load()?;
    let play = Dataset::open(&args.play)
        .with_context(|| format!("opening play data {}", args.play.display()))?;
    let bar = progress(play.frames() as u64, "label");
    let summary = label_play_data(&play, &args.out, &cfg, &mut |p| {
        bar.set_position(p.frames_done as u64)
    })
    .with_context(|| {
        format!(
            "labelling {} into {}",
            args.play.display(),
            args.out.display()
        )
    })?;
    bar.finish_and_clear();

    let mut out = serde_json::to_value(&summary)?;
    out["labels"] = json!(args.out);
    if let Some(per_camera) = args.viz {
        let dir = args.out.join("viz");
        let files = viz::write_visualisations(&args.out, &dir, per_camera)?;
        out["viz_dir"] = json!(dir);
        out["viz_files"] = json!(files.len());
    }
    report(args.json, &out);
    Ok(())
}
