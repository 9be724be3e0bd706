//! `vapo`: the command-line front end of the VAPO pipeline.
//!
//! Every command that reports figures accepts `--json` and then prints one JSON object as
//! the last line of stdout. Errors go to stderr with a non-zero exit code.

mod affordance;
mod bench;
mod config;
mod demo;
mod experiment;
mod label;
mod output;
mod play;
mod policy;
mod pretrained;
mod render;
mod sim;
mod tidy;
mod torch;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "vapo",
    version,
    about = "Visual Affordance-guided Policy Optimization, in Rust"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Simulator tools: forward kinematics, scripted oracles.
    Sim(sim::SimArgs),
    /// Speed measurements (never asserted in tests).
    Bench(bench::BenchArgs),
    /// The end-to-end demo on small built-in defaults.
    Demo(demo::DemoArgs),
    /// Camera snapshots and calibration, or an oracle episode as a video.
    Render(render::RenderArgs),
    /// Train one camera's affordance model on a labelled dataset (or resume a run).
    TrainAffordance(affordance::TrainArgs),
    /// Score a trained affordance model on any labelled dataset.
    EvalAffordance(affordance::EvalArgs),
    /// Draw a trained model's detections on fresh simulator frames (paper Figure 2 style).
    PredictAffordance(affordance::PredictArgs),
    /// Play data from the scripted teleoperator: one compressed npz per episode.
    Collect(play::CollectArgs),
    /// Play-data tools: view an episode.
    Play(play::PlayArgs),
    /// Convert a real robot's recordings (PNG folders, CSV/JSON lines, calibration) to play data.
    Import(play::ImportArgs),
    /// Self-supervised affordance labels from play data.
    Label(label::LabelArgs),
    /// Train the VAPO policy or the local-SAC baseline on the lift or the drawer task (or
    /// resume a run).
    TrainPolicy(policy::TrainPolicyArgs),
    /// Evaluate a trained policy: every object of a set as the target in turn (lift), or
    /// drawer scenes (drawer).
    Eval(policy::EvalArgs),
    /// A trained policy's networks on their own (a few MB, without the replay and optimiser
    /// state), to ship or to evaluate with `vapo eval --policy`.
    ExportPolicy(policy::ExportPolicyArgs),
    /// Policy runs side by side, grouped by method and settings (runs that differ only in the
    /// seed are one group): steps to the success thresholds and their ratio, the points where
    /// VAPO's mean curve is at or above local-SAC's, and a plot with the seeds' spread.
    Compare(policy::CompareArgs),
    /// The paper's tidy-up experiment in simulation: a trained policy clears tables into a bin.
    TidyUp(tidy::TidyUpArgs),
    /// The paper's claims end to end (play, labels, models, policies, evaluation), resumable,
    /// with DIR/report.md and DIR/summary.json.
    Experiment(experiment::ExperimentArgs),
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Sim(args) => sim::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Demo(args) => demo::run(args),
        Command::Render(args) => render::run(args),
        Command::TrainAffordance(args) => affordance::train(args),
        Command::EvalAffordance(args) => affordance::eval(args),
        Command::PredictAffordance(args) => affordance::predict(args),
        Command::Collect(args) => play::run_collect(args),
        Command::Play(args) => play::run_play(args),
        Command::Import(args) => play::run_import(args),
        Command::Label(args) => label::run(args),
        Command::TrainPolicy(args) => policy::train(args),
        Command::Eval(args) => policy::eval(args),
        Command::ExportPolicy(args) => policy::export(args),
        Command::Compare(args) => policy::compare(args),
        Command::TidyUp(args) => tidy::run(args),
        Command::Experiment(args) => experiment::run(args),
    };
    if let Err(err) = result {
        eprintln!("error: {}", output::error_chain(&err));
        std::process::exit(1);
    }
}
