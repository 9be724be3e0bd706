//! `vapo bench`: speed measurements. Timings here are the only place speed is measured.

use crate::config::ConfigArgs;
use crate::output::report;
use anyhow::Result;
use clap::{Args, ValueEnum};
use rand::Rng;
use rand_chacha::rand_core::SeedableRng;
use serde_json::{json, Map, Value};
use std::time::Instant;
use vapo_affordance::camera::Camera;
use vapo_affordance::inference::bench_detection;
use vapo_affordance::model::{DeviceChoice, ModelConfig};
use vapo_affordance::train::bench_unet_step;
use vapo_agent::bench::{bench_agent_step, bench_update, PAPER_ACTION, PAPER_OBS};
use vapo_agent::task::Method;
use vapo_agent::SacConfig;
use vapo_sim::control::{Action, ActionMode};
use vapo_sim::env::{Env, EnvConfig, TaskKind};
use vapo_sim::{objects, scene};

#[derive(Args)]
pub struct BenchArgs {
    /// What to measure.
    #[arg(value_enum, default_value = "sim")]
    target: BenchTarget,
    /// Scale the number of repetitions (1 = default).
    #[arg(long, default_value_t = 1.0)]
    scale: f64,
    /// libtorch CPU threads for the nn target.
    #[arg(long, default_value_t = 1)]
    threads: i32,
    #[arg(long)]
    json: bool,
    /// `nn` only: overrides of the CPU layout's SAC settings (`SacConfig` keys, e.g. `--set
    /// hidden_dim=128`), so that a candidate layout is timed beside the default.
    #[command(flatten)]
    sac: ConfigArgs,
}

#[derive(Clone, Copy, ValueEnum)]
enum BenchTarget {
    Sim,
    /// The affordance model (a training step, detections on one image) and SAC (an update in
    /// the paper's and the CPU layout, one action).
    Nn,
    /// Play-data collection: recording, and encoding at deflate levels 0, 1 and 6.
    Play,
}

pub fn run(args: BenchArgs) -> Result<()> {
    let mut out = Map::new();
    match args.target {
        BenchTarget::Sim => bench_sim(args.scale, &mut out)?,
        BenchTarget::Nn => bench_nn(args.scale, args.threads, &args.sac, &mut out)?,
        BenchTarget::Play => bench_play(args.scale, &mut out)?,
    }
    report(args.json, &Value::Object(out));
    Ok(())
}

fn bench_play(scale: f64, out: &mut Map<String, Value>) -> Result<()> {
    let cfg = vapo_play::recorder::CollectConfig {
        frames_per_episode: ((300.0 * scale).ceil() as usize).max(1),
        ..Default::default()
    };
    let bench = vapo_play::recorder::bench_collect(&cfg, 0, &[0, 1, 6])?;
    if let Value::Object(fields) = serde_json::to_value(bench)? {
        out.extend(fields);
    }
    Ok(())
}

/// Rate of `f` in calls per second over `n` calls.
fn rate(n: usize, mut f: impl FnMut()) -> f64 {
    let start = Instant::now();
    for _ in 0..n {
        f();
    }
    n as f64 / start.elapsed().as_secs_f64()
}

fn bench_sim(scale: f64, out: &mut Map<String, Value>) -> Result<()> {
    let n = |base: f64| ((base * scale).ceil() as usize).max(1);
    // The lift task's pickup actions in a play env, which never terminates; segmentation on
    // for the robot's pixel count below.
    let mut cfg = EnvConfig {
        task: TaskKind::Play,
        action_mode: Some(ActionMode::Pickup),
        max_steps: usize::MAX,
        ..Default::default()
    };
    cfg.render.renderer.outputs.seg = true;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let pool = objects::select(&cfg.scene.objects)?;
    let drawn = scene::draw_objects(&cfg.scene, &pool, &mut rng);
    let mut world = scene::build(&cfg.scene, &cfg.physics, &drawn, &mut rng)?;
    let mut env = Env::new(cfg)?;
    env.reset(0)?;
    out.insert(
        "physics_steps_per_s".into(),
        json!(rate(n(20000.0), || world.step_physics())),
    );
    out.insert(
        "physics_steps_per_s_all_awake".into(),
        json!(rate(n(5000.0), || {
            world.wake_all();
            world.step_physics()
        })),
    );
    let rate_env = rate(n(1500.0), || {
        let a: [f64; 5] = std::array::from_fn(|i| {
            if i == 4 {
                1.0
            } else {
                rng.random_range(-1.0..1.0)
            }
        });
        env.step(&Action::Pickup(a)).expect("bench step");
    });
    out.insert("env_steps_per_s".into(), json!(rate_env));
    // The RL env: the lift task rendering the gripper camera (what `python -m vapo.bench`
    // compares its Python path with).
    let mut lift = EnvConfig {
        task: TaskKind::Lift,
        ..Default::default()
    };
    lift.render.gripper_camera = true;
    out.insert(
        "env_steps_per_s_lift_gripper_camera".into(),
        json!(vapo_sim::bench::env_steps_per_s(lift, n(600.0), 0)?),
    );
    // Rendering of the settled tabletop scene with the robot in view.
    let rig = env.camera_rig().clone();
    let renderer = env.renderer().clone();
    let items = world.render_items();
    let gripper_cam = rig.gripper_camera(&world.tcp_pose());
    let mut frame = vapo_sim::render::Frame::default();
    let static_hz = rate(n(300.0), || {
        renderer.render_into(&rig.static_camera, &items, &mut frame)
    });
    out.insert("render_static_ms".into(), json!(1000.0 / static_hz));
    let gripper_hz = rate(n(1000.0), || {
        renderer.render_into(&gripper_cam, &items, &mut frame)
    });
    out.insert("render_gripper_ms".into(), json!(1000.0 / gripper_hz));
    let robot_pixels = renderer
        .render(&rig.static_camera, &items)
        .seg
        .iter()
        .filter(|&&s| s == vapo_sim::world::seg::ROBOT)
        .count();
    out.insert("render_static_robot_pixels".into(), json!(robot_pixels));
    let ik = vapo_sim::robot::kinematics::benchmark_inverse(n(200.0), 4);
    out.insert("ik_warm_step_us".into(), json!(ik.warm_step_micros));
    out.insert("ik_cold_us".into(), json!(ik.cold_micros));
    out.insert(
        "substeps_per_env_step".into(),
        json!(env.world().expect("reset").substeps()),
    );
    Ok(())
}

/// The neural-network figures, all on the CPU: `unet_step_ms` (the default
/// static model, batch 32 of 1x200x200, forward + backward + Adam; compare with
/// `python bench/pytorch_reference.py unet`), and per camera the detection of one image
/// (`affordance_*_ms` = model + Hough voting, with both parts); then SAC on 5 x 64 x 64 images
/// and a 7-value state (`sac_update_ms`: one full critic, actor and temperature update in the
/// paper's layout at batch 256; `act_ms`: one deterministic action in it; compare with
/// `python bench/pytorch_reference.py sac`); the CPU layout (`SacConfig::default()` with the
/// `--set` overrides): `sac_update_ms_cpu`, its parts `sac_update_parts_ms_cpu` (each
/// `UpdatePart` timed within the same updates), `replay_push_ms_cpu`, `replay_sample_ms_cpu`,
/// `act_ms_cpu` and `act_sample_ms_cpu`; and the policy's training loop on the lift task in
/// the CPU layout (`agent_env_step_ms`: one VAPO step, rendering the gripper camera, the
/// gripper model, acting, the env step and one update; `agent_episode_start_ms`: a reset with
/// the static camera, the static detection and the approach; the same for local-SAC with
/// `_local_sac`), with the env's parts on their own (`agent_physics_ms`: one control step
/// rendering nothing; `agent_render_static_ms`, `agent_render_gripper_ms`: one render).
fn bench_nn(
    scale: f64,
    threads: i32,
    sac: &ConfigArgs,
    out: &mut Map<String, Value>,
) -> Result<()> {
    crate::torch::configure(threads)?;
    let n = |base: f64| ((base * scale).ceil() as usize).max(1);
    let static_model = ModelConfig::for_camera(Camera::Static);
    out.insert("torch_threads".into(), json!(threads));
    out.insert(
        "unet_step_ms".into(),
        json!(bench_unet_step(&static_model, 32, n(3.0))?),
    );
    for camera in [Camera::Static, Camera::Gripper] {
        let timing = bench_detection(camera, n(20.0))?;
        out.insert(format!("affordance_{camera}_ms"), json!(timing.total_ms()));
        out.insert(
            format!("unet_{camera}_inference_ms"),
            json!(timing.model_ms),
        );
        out.insert(format!("hough_{camera}_ms"), json!(timing.hough_ms));
    }
    let paper = SacConfig {
        device: DeviceChoice::Cpu,
        ..SacConfig::paper()
    };
    let timing = bench_update(&paper, PAPER_OBS, PAPER_ACTION, n(3.0))?;
    out.insert("sac_update_ms".into(), json!(timing.update_ms));
    out.insert("act_ms".into(), json!(timing.act_ms));
    let cpu = SacConfig {
        device: DeviceChoice::Cpu,
        ..sac.load::<SacConfig>()?
    };
    cpu.validate()?;
    let timing = bench_update(&cpu, PAPER_OBS, PAPER_ACTION, n(3.0))?;
    out.insert("sac_update_ms_cpu".into(), json!(timing.update_ms));
    out.insert("sac_batch_cpu".into(), json!(cpu.batch_size));
    let parts: Map<String, Value> = timing
        .parts_ms
        .iter()
        .map(|(part, ms)| {
            (
                json!(part).as_str().unwrap_or_default().to_string(),
                json!(ms),
            )
        })
        .collect();
    out.insert("sac_update_parts_ms_cpu".into(), Value::Object(parts));
    out.insert("replay_push_ms_cpu".into(), json!(timing.replay_push_ms));
    out.insert(
        "replay_sample_ms_cpu".into(),
        json!(timing.replay_sample_ms),
    );
    out.insert("act_ms_cpu".into(), json!(timing.act_ms));
    out.insert("act_sample_ms_cpu".into(), json!(timing.act_sample_ms));
    for (method, suffix) in [(Method::Vapo, ""), (Method::LocalSac, "_local_sac")] {
        let timing = bench_agent_step(&cpu, method, n(30.0) as u64)?;
        out.insert(format!("agent_env_step_ms{suffix}"), json!(timing.step_ms));
        out.insert(
            format!("agent_episode_start_ms{suffix}"),
            json!(timing.start_ms),
        );
        if method == Method::Vapo {
            out.insert("agent_physics_ms".into(), json!(timing.physics_ms));
            out.insert(
                "agent_render_static_ms".into(),
                json!(timing.render_static_ms),
            );
            out.insert(
                "agent_render_gripper_ms".into(),
                json!(timing.render_gripper_ms),
            );
        }
    }
    Ok(())
}
