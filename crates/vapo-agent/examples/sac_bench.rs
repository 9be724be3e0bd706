//! Scratch timing of SAC updates.
use vapo_affordance::model::DeviceChoice;
use vapo_agent::bench::{bench_update, PAPER_ACTION, PAPER_OBS};
use vapo_agent::{ActionSpec, EncoderLayout, ObsSpec, SacConfig};
fn main() {
    tch::set_num_threads(1);
    let args: Vec<String> = std::env::args().collect();
    let reps: usize = args.get(1).map_or(5, |a| a.parse().unwrap());
    let cpu = SacConfig {
        device: DeviceChoice::Cpu,
        ..SacConfig::default()
    };
    let pend = ObsSpec {
        image_channels: 0,
        state_dim: 3,
    };
    let pa = ActionSpec {
        continuous: 1,
        gripper: false,
    };
    for (name, config, o, a) in [
        (
            "pendulum 2x256 b256",
            SacConfig {
                layers: 2,
                batch_size: 256,
                ..cpu.clone()
            },
            pend,
            pa,
        ),
        (
            "pendulum 2x64 b64",
            SacConfig {
                layers: 2,
                hidden_dim: 64,
                batch_size: 64,
                ..cpu.clone()
            },
            pend,
            pa,
        ),
        ("shared b128", cpu.clone(), PAPER_OBS, PAPER_ACTION),
        (
            "separate b256",
            SacConfig {
                encoder: EncoderLayout::Separate,
                batch_size: 256,
                shift_px: 0,
                ..cpu.clone()
            },
            PAPER_OBS,
            PAPER_ACTION,
        ),
    ] {
        let (u, act) = bench_update(&config, o, a, reps).unwrap();
        println!("{name}: update {u:.2} ms act {act:.3} ms");
    }
}
