//! The demo's figures (`DIR/summary.json`) and `DIR/report.md`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;
use vapo_affordance::labels::LabelSummary;
use vapo_affordance::run::TrainingSummary;
use vapo_affordance::scenes::Detections;
use vapo_play::recorder::CollectSummary;
use vapo_sim::oracle::{DrawerReport, LiftReport};

use crate::eval::EvalReport;
use crate::policy_run::Summary;
use crate::tidy::TidyReport;
use crate::trained::Evaluated;

/// `DIR/summary.json`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DemoReport {
    /// Wall time of the whole demo.
    pub seconds: f64,
    /// The brief VAPO run's on the seen objects; none without it.
    pub success_rate: Option<f64>,
    /// The pretrained lift policy's; none when there is none.
    pub pretrained_success_rate: Option<Columns<f64>>,
    pub policy: PolicyRows,
    pub oracle_lift: LiftReport,
    pub oracle_drawer: DrawerReport,
    pub collect: CollectSummary,
    pub label: Labelled,
    /// The brief affordance models, by camera; empty when none trained.
    pub train: BTreeMap<String, TrainingSummary>,
    /// The detections drawn, by model and objects.
    pub overlays: BTreeMap<String, Overlay>,
    pub files: DemoFiles,
}

/// A figure on the seen and on the unseen objects.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Columns<T> {
    pub seen: T,
    pub unseen: T,
}

/// The labelling and its figures.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Labelled {
    #[serde(flatten)]
    pub summary: LabelSummary,
    pub labels: PathBuf,
    pub viz_dir: PathBuf,
    pub viz_files: usize,
}

/// One model's detections on fresh scenes.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Overlay {
    pub dir: PathBuf,
    pub summary: Detections,
}

/// The evaluated policies, each on the affordance models in `pretrained`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PolicyRows {
    pub pretrained: PathBuf,
    pub brief: Option<BriefRow>,
    pub shipped: Option<ShippedRow>,
    pub scripted: Columns<Evaluated>,
}

/// The brief VAPO training and its evaluations.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BriefRow {
    #[serde(flatten)]
    pub columns: Columns<Evaluated>,
    pub train: Summary,
    pub run: PathBuf,
    pub learning_curve: PathBuf,
}

/// The pretrained lift policy's evaluations and its tables.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ShippedRow {
    #[serde(flatten)]
    pub columns: Columns<Evaluated>,
    pub dir: PathBuf,
    /// Env steps its run had trained.
    pub steps: u64,
    /// None without a GIF.
    pub tidy_up: Option<TidyReport>,
    pub video: Option<PathBuf>,
}

/// Every folder and file the demo wrote.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DemoFiles {
    pub play_data: PathBuf,
    pub labels: PathBuf,
    pub label_figures: PathBuf,
    pub static_model: Option<PathBuf>,
    pub gripper_model: Option<PathBuf>,
    pub overlays: PathBuf,
    pub pretrained: PathBuf,
    pub policy_run: Option<PathBuf>,
    pub shipped_policy_video: Option<PathBuf>,
    pub report: PathBuf,
}

/// An evaluation's success rate and its count, as `0.40 (6 of 15)`.
pub fn rate(report: &EvalReport) -> String {
    format!(
        "{:.2} ({} of {})",
        report.success_rate, report.successes, report.episodes
    )
}

impl PolicyRows {
    /// The rows present, with their labels.
    pub fn rows(&self) -> Vec<(String, &Columns<Evaluated>)> {
        let mut rows = Vec::new();
        if let Some(brief) = &self.brief {
            let label = format!("VAPO trained by the demo, {} env steps", brief.train.steps);
            rows.push((label, &brief.columns));
        }
        if let Some(shipped) = &self.shipped {
            rows.push((
                format!("VAPO shipped, {} env steps", shipped.steps),
                &shipped.columns,
            ));
        }
        rows.push((
            "scripted row (approach, straight down, close)".to_string(),
            &self.scripted,
        ));
        rows
    }
}

impl DemoReport {
    /// `DIR/report.md`: what ran, the figures, and links to the pictures (relative to `dir`).
    pub fn markdown(&self, dir: &Path) -> String {
        let rel = |p: &Path| p.strip_prefix(dir).unwrap_or(p).display().to_string();
        let mut md = String::from("# vapo demo\n\n");
        md.push_str(&format!(
            "Ran in {:.0} s: a small preset of the stages of `vapo experiment`, in-process; each \
             is also a single `vapo` command (docs/cli.md) to rerun by hand, larger.\n\n",
            self.seconds
        ));
        md.push_str("## Simulator and play\n\n");
        md.push_str(&format!(
            "- Ground-truth oracle (evaluation only): lifted {}/{} seen objects; drawer opened {}/{}.\n\
             - Play: {} episodes, {} of {} grasps held.\n\n",
            self.oracle_lift.successes,
            self.oracle_lift.objects,
            self.oracle_drawer.successes,
            self.oracle_drawer.episodes,
            self.collect.episodes,
            self.collect.grasps_held,
            self.collect.grasp_attempts,
        ));
        md.push_str("## Affordance models trained by the demo\n\n");
        if self.train.is_empty() {
            md.push_str("Skipped (`--epochs 0`).\n");
        } else {
            md.push_str("| camera | val_iou | centre_recall |\n|---|---|---|\n");
        }
        for (camera, summary) in &self.train {
            let figure = |value: Option<f64>| format!("{:.3}", value.unwrap_or(f64::NAN));
            let last = summary.last.as_ref().map(|l| &l.validation);
            md.push_str(&format!(
                "| {camera} | {} | {} |\n",
                figure(last.and_then(|v| v.val_iou)),
                figure(last.and_then(|v| v.centre_recall))
            ));
        }
        md.push_str(
            "\nDetections on fresh scenes, by the models above and by the shipped static model \
             (`shipped_static_model_*`, trained on 360 play scenes), the same scenes for each:\n\n",
        );
        for (name, overlay) in &self.overlays {
            for file in &overlay.summary.files {
                if file.extension().is_some_and(|e| e == "png") {
                    md.push_str(&format!("![{name}]({})\n", rel(file)));
                }
            }
        }
        let policy = &self.policy;
        md.push_str(&format!(
            "\n## Policy\n\nEvery row on the affordance models in `{}` (those shipped with vapo \
             unless `--pretrained` named others; the brief models above cannot yet find objects \
             from the static camera), one deterministic episode per object, the same scenes for \
             every row. A brief training shows the loop working, not the method's result; the \
             shipped policy is a full run's (assets/pretrained/README.md).\n\n\
             | policy | seen objects | unseen objects |\n|---|---|---|\n",
            rel(&policy.pretrained)
        ));
        for (label, columns) in policy.rows() {
            md.push_str(&format!(
                "| {label} | {} | {} |\n",
                rate(&columns.seen.report),
                rate(&columns.unseen.report)
            ));
        }
        if policy.shipped.is_none() {
            md.push_str("\nThis vapo ships no trained policy.\n");
        }
        if let Some(brief) = &policy.brief {
            md.push_str(&format!(
                "\n![learning curve of the brief training]({})\n",
                rel(&brief.learning_curve)
            ));
        }
        let tidy = policy.shipped.as_ref().and_then(|s| s.tidy_up.as_ref());
        for scene in tidy.into_iter().flat_map(|t| &t.scenes) {
            if let Some(video) = &scene.video {
                md.push_str(&format!(
                    "\nThe shipped policy clearing a table (the static camera, the current target \
                     marked, and the gripper camera): {} of {} objects into the bin.\n\n\
                     ![shipped policy]({})\n",
                    scene.cleared,
                    scene.placed,
                    rel(video)
                ));
            }
        }
        md.push_str("\n## Files\n\n");
        let files = serde_json::to_value(&self.files).expect("paths serialise");
        for (name, file) in files.as_object().into_iter().flatten() {
            if let Some(file) = file.as_str() {
                md.push_str(&format!("- {name}: `{}`\n", rel(Path::new(file))));
            }
        }
        md
    }
}
