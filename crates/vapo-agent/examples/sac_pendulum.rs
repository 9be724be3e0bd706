//! SAC's state-only path on Pendulum-v1, against Stable-Baselines3's SAC (a mean return of
//! about -150 to -200 after 20k steps):
//!
//!     cargo run --release -p vapo-agent --example sac_pendulum -- --steps 20000 --seed 0 --json
//!
//! prints `{"steps", "eval_return", "wall_s", "updates_per_s"}`: the mean return of 10
//! deterministic evaluation episodes after training. The trunk is the D2RL trunk with 2 layers
//! of 256 (Stable-Baselines3's default network is 2 x 256; the paper's 4 layers cost 6x as
//! much per update), the rest the paper's settings. `--threads N` sets libtorch's threads
//! (default 1); `--batch N`, `--layers N` and `--hidden N` change the network.

use std::time::Instant;

use vapo_affordance::model::DeviceChoice;
use vapo_agent::pendulum::Pendulum;
use vapo_agent::{mean_return, Environment, SacConfig, Trainer};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let (mut steps, mut seed, mut json, mut threads) = (20_000u64, 0u64, false, 1i32);
    let mut config = SacConfig {
        layers: 2,
        device: DeviceChoice::Cpu,
        ..SacConfig::paper()
    };
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        let mut value = || args.next().ok_or_else(|| format!("{arg} needs a value"));
        match arg.as_str() {
            "--steps" => steps = value()?.parse()?,
            "--seed" => seed = value()?.parse()?,
            "--threads" => threads = value()?.parse()?,
            "--batch" => config.batch_size = value()?.parse()?,
            "--layers" => config.layers = value()?.parse()?,
            "--hidden" => config.hidden_dim = value()?.parse()?,
            "--json" => json = true,
            other => return Err(format!("unknown argument {other}").into()),
        }
    }
    tch::set_num_threads(threads);
    let mut env = Pendulum::new();
    let mut run = Trainer::new(config, env.obs_spec(), env.action_spec(), seed)?;
    let start = Instant::now();
    while run.step() < steps {
        let record = run.run_episode(&mut env, steps)?;
        if !json && record.episode % 10 == 0 {
            eprintln!(
                "step {} episode {} return {:.1}",
                record.step, record.episode, record.episode_return
            );
        }
    }
    let wall_s = start.elapsed().as_secs_f64();
    let (eval_return, _) = mean_return(&mut run.sac, &mut env, 10, seed)?;
    let report = serde_json::json!({
        "steps": steps,
        "eval_return": eval_return,
        "wall_s": wall_s,
        "updates_per_s": run.sac.updates() as f64 / wall_s,
        "seed": seed,
    });
    println!(
        "{}",
        if json {
            report.to_string()
        } else {
            serde_json::to_string_pretty(&report)?
        }
    );
    Ok(())
}
