//! Env-level behaviour: the checker on every scene and task, oracles that must lift and open,
//! objects at rest, bad input.

use vapo_sim::check::check_env;
use vapo_sim::control::{tcp_yaw, top_down, Action, ActionMode};
use vapo_sim::env::{layout_seed, Env, EnvConfig, EnvError, TaskKind};
use vapo_sim::math::{Iso, UnitQuaternion, Vector3};
use vapo_sim::objects;
use vapo_sim::oracle;
use vapo_sim::scene::SceneKind;

fn config(kind: SceneKind, task: TaskKind) -> EnvConfig {
    let mut cfg = EnvConfig {
        task,
        max_steps: 40,
        ..Default::default()
    };
    cfg.scene.kind = kind;
    cfg
}

#[test]
fn env_checker_passes_on_every_scene_and_task() {
    for (kind, task) in [
        (SceneKind::Tabletop, TaskKind::Play),
        (SceneKind::Tabletop, TaskKind::Lift),
        (SceneKind::Drawer, TaskKind::Drawer),
        (SceneKind::Drawer, TaskKind::Play),
    ] {
        check_env(&config(kind, task), 15).unwrap_or_else(|e| panic!("{kind:?}/{task:?}: {e}"));
    }
}

#[test]
fn env_checker_passes_in_every_action_mode() {
    for mode in [
        ActionMode::Pickup,
        ActionMode::Relative,
        ActionMode::Absolute,
    ] {
        let mut cfg = config(SceneKind::Tabletop, TaskKind::Lift);
        cfg.action_mode = Some(mode);
        check_env(&cfg, 10).unwrap_or_else(|e| panic!("{mode}: {e}"));
    }
}

#[test]
fn env_checker_covers_rendered_observations() {
    let mut cfg = config(SceneKind::Tabletop, TaskKind::Play);
    cfg.render.static_camera = true;
    cfg.render.gripper_camera = true;
    cfg.render.renderer.outputs.seg = true;
    check_env(&cfg, 3).unwrap();
    let mut env = Env::new(cfg).unwrap();
    let obs = env.reset(0).unwrap();
    let static_cam = obs.images.static_cam.expect("static image");
    let gripper = obs.images.gripper_cam.expect("gripper image");
    assert_eq!(
        (static_cam.width, static_cam.height, static_cam.rgb.len()),
        (200, 200, 120_000)
    );
    assert_eq!((gripper.width, gripper.height), (64, 64));
    // Every object of the scene is seen by the static camera.
    let world = env.world().unwrap();
    for object in world.objects() {
        let pixels = static_cam
            .seg
            .iter()
            .filter(|&&s| s == object.seg_id)
            .count();
        assert!(
            pixels > 20,
            "{} covers only {pixels} static pixels",
            object.spec.name
        );
    }
}

/// The protocol of `vapo sim oracle --objects all` (docs/performance.md: 30 of 30).
#[test]
fn oracle_lifts_at_least_27_of_30_objects() {
    let cfg = config(SceneKind::Tabletop, TaskKind::Lift);
    let mut calls = 0;
    let lifted = oracle::lift_every_object(&cfg, "all", 0, &mut |_, _| calls += 1).unwrap();
    assert_eq!(
        (lifted.objects, lifted.per_object.len(), calls),
        (30, 30, 30)
    );
    let failed: Vec<_> = lifted.per_object.iter().filter(|(_, ok)| !**ok).collect();
    assert!(lifted.successes >= 27, "oracle failed on {failed:?}");
    assert!(lifted.skipped.is_empty(), "{:?}", lifted.skipped);
}

#[test]
fn a_lift_scene_puts_the_target_first_among_distinct_others() {
    let pool = objects::select("seen").unwrap();
    let scene = oracle::scene_for_target(&pool, &pool[3], 5, 7);
    assert_eq!(scene.len(), 5);
    assert_eq!(scene[0].name, pool[3].name);
    assert!(scene[1..].iter().all(|o| o.name != pool[3].name));
    assert_eq!(scene, oracle::scene_for_target(&pool, &pool[3], 5, 7));
    assert_ne!(scene, oracle::scene_for_target(&pool, &pool[3], 5, 8));
    assert_eq!(
        oracle::scene_for_target(&pool[..2], &pool[0], 5, 7).len(),
        2
    );
}

#[test]
fn oracle_opens_the_drawer() {
    let mut cfg = config(SceneKind::Drawer, TaskKind::Drawer);
    cfg.action_mode = Some(ActionMode::Absolute);
    let mut env = Env::new(cfg).unwrap();
    let opened = (0..5)
        .filter(|&s| oracle::open_drawer(&mut env, s).unwrap().success)
        .count();
    assert!(opened >= 4, "drawer opened in {opened} of 5 episodes");
    assert!(env.world().unwrap().drawer_opening() >= 0.15 || opened < 5);
}

#[test]
fn closing_on_nothing_fails_the_lift() {
    let mut cfg = config(SceneKind::Tabletop, TaskKind::Lift);
    cfg.action_mode = Some(ActionMode::Absolute);
    let mut env = Env::new(cfg).unwrap();
    let obs = env.reset(2).unwrap();
    let mut high = obs.robot.tcp_pose();
    high.translation.vector.z = 0.3;
    let step = env
        .step(&Action::Absolute {
            tcp: high,
            close_gripper: true,
        })
        .unwrap();
    assert!(step.terminated && !step.info.success && step.info.lifted_object.is_none());
}

/// Every object of seeds 0-5, thin ones included (with rapier's contact clustering on, a
/// screwdriver and two spatulas crept 1-5 mm here: docs/simulator.md).
#[test]
fn objects_at_rest_stay_put_and_nothing_passes_through_the_table() {
    let mut cfg = config(SceneKind::Tabletop, TaskKind::Play);
    cfg.max_steps = 100;
    let mut env = Env::new(cfg).unwrap();
    for seed in 0..6 {
        env.reset(seed).unwrap();
        let n = env.world().unwrap().objects().len();
        let before: Vec<Iso> = (0..n)
            .map(|i| env.world().unwrap().object_pose(i))
            .collect();
        let still = env.world().unwrap().tcp_pose();
        for _ in 0..60 {
            env.step(&Action::Absolute {
                tcp: still,
                close_gripper: false,
            })
            .unwrap();
        }
        let world = env.world().unwrap();
        for (i, pose) in before.iter().enumerate() {
            let drift = (world.object_pose(i).translation.vector - pose.translation.vector).norm();
            assert!(
                drift < 1e-3,
                "seed {seed}: {} drifted {drift} m in 2 s",
                world.objects()[i].spec.name
            );
            let min_z = world.object_min_z(i);
            assert!(
                min_z > -0.005,
                "{} sank {min_z} m into the table",
                world.objects()[i].spec.name
            );
        }
    }
}

#[test]
fn the_hand_is_blocked_above_the_table_and_pushes_no_object_into_it() {
    let mut env = Env::new(config(SceneKind::Tabletop, TaskKind::Play)).unwrap();
    env.reset(1).unwrap();
    let world = env.world().unwrap();
    // Push straight down onto the first object's centre, then far below the table.
    let pose = world.object_pose(0);
    let target = Iso::from_parts(
        vapo_sim::math::Translation3::new(pose.translation.x, pose.translation.y, -0.2),
        vapo_sim::control::top_down(0.0),
    );
    let mut blocked = false;
    for _ in 0..40 {
        let step = env
            .step(&Action::Absolute {
                tcp: target,
                close_gripper: false,
            })
            .unwrap();
        blocked |= step.info.motion.blocked;
        let tcp = step.obs.robot.tcp_pos;
        assert!(tcp[2] >= 0.005 - 1e-9, "TCP went to z = {}", tcp[2]);
    }
    let world = env.world().unwrap();
    let min_z = world.object_min_z(0);
    assert!(
        min_z > -0.005,
        "{} pushed {min_z} m into the table",
        world.objects()[0].spec.name
    );
    // The fingers straddle or stop on the object; either way the motion reports the block.
    assert!(
        blocked,
        "a target below the table was never reported as blocked"
    );
}

#[test]
fn bad_actions_are_errors() {
    let mut cfg = config(SceneKind::Tabletop, TaskKind::Play);
    cfg.action_mode = Some(ActionMode::Pickup);
    let mut env = Env::new(cfg.clone()).unwrap();
    assert!(matches!(
        env.step(&Action::Pickup([0.0; 5])),
        Err(EnvError::NotReset)
    ));
    env.reset(0).unwrap();
    for bad in [
        Action::Pickup([0.0, f64::NAN, 0.0, 0.0, 1.0]),
        Action::Pickup([0.0, 0.0, -1.5, 0.0, 1.0]),
    ] {
        assert!(
            matches!(env.step(&bad), Err(EnvError::Action(_))),
            "{bad:?} accepted"
        );
    }
    cfg.action_mode = Some(ActionMode::Relative);
    let mut env = Env::new(cfg.clone()).unwrap();
    env.reset(0).unwrap();
    let bad = Action::Relative([0.0, 0.0, 0.0, 0.0, 0.0, f64::NEG_INFINITY, 1.0]);
    assert!(matches!(env.step(&bad), Err(EnvError::Action(_))));
    cfg.action_mode = Some(ActionMode::Absolute);
    let mut env = Env::new(cfg).unwrap();
    env.reset(0).unwrap();
    let mut nan_pose = env.world().unwrap().tcp_pose();
    nan_pose.translation.vector.x = f64::NAN;
    let bad = Action::Absolute {
        tcp: nan_pose,
        close_gripper: false,
    };
    assert!(matches!(env.step(&bad), Err(EnvError::Action(_))));
    assert_eq!(env.steps(), 0, "a rejected action counted as a step");
}

#[test]
fn each_task_takes_its_own_action_mode_and_rejects_the_others() {
    for (kind, task, mode, dim) in [
        (SceneKind::Tabletop, TaskKind::Lift, ActionMode::Pickup, 5),
        (SceneKind::Drawer, TaskKind::Drawer, ActionMode::Relative, 7),
        (SceneKind::Tabletop, TaskKind::Play, ActionMode::Absolute, 7),
    ] {
        let mut env = Env::new(config(kind, task)).unwrap();
        let space = env.action_space();
        assert_eq!((space.mode, env.action_dim()), (mode, dim), "{task:?}");
        assert_eq!((space.low.len(), space.high.len()), (dim, dim));
        assert!(space.low.iter().zip(&space.high).all(|(lo, hi)| lo < hi));
        env.reset(0).unwrap();
        let tcp = env.world().unwrap().tcp_pose();
        for other in [
            Action::Pickup([0.0, 0.0, 0.0, 0.0, 1.0]),
            Action::Relative([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]),
            Action::Absolute {
                tcp,
                close_gripper: false,
            },
        ] {
            let result = env.step(&other);
            if other.mode() == mode {
                result.unwrap_or_else(|e| panic!("{task:?} rejected its own {mode} action: {e}"));
            } else {
                let error = result.expect_err("an action of another mode was accepted");
                assert!(
                    matches!(error, EnvError::ActionMode { expected, got } if expected == mode && got == other.mode()),
                    "{error}"
                );
                assert!(
                    error.to_string().contains(&format!("takes {mode} actions")),
                    "{error}"
                );
            }
        }
        assert_eq!(
            env.steps(),
            1,
            "only the action of the env's mode was a step"
        );
    }
    // Vectors of the mode's length convert; others are named errors.
    let values = [0.5, 0.0, 0.3, std::f64::consts::PI, 0.0, 0.0, -1.0];
    let action = Action::from_values(ActionMode::Absolute, &values).unwrap();
    assert!(action.close_gripper() && action.mode() == ActionMode::Absolute);
    assert!(Action::from_values(ActionMode::Pickup, &values).is_err());
    assert!(Action::from_values(ActionMode::Pickup, &[0.0, 0.0, 3.0, 0.0, 1.0]).is_err());
}

#[test]
fn a_default_rl_observation_holds_no_segmentation() {
    let mut cfg = EnvConfig::default();
    cfg.render.static_camera = true;
    cfg.render.gripper_camera = true;
    let obs = Env::new(cfg.clone()).unwrap().reset(0).unwrap();
    for frame in [
        obs.images.static_cam.unwrap(),
        obs.images.gripper_cam.unwrap(),
    ] {
        assert!(frame.seg.is_empty(), "a learner's frame holds segmentation");
        assert_eq!(frame.rgb.len(), frame.width * frame.height * 3);
        assert_eq!(frame.depth.len(), frame.width * frame.height);
    }
    // Labelling and evaluation ask for it.
    cfg.render.renderer.outputs.seg = true;
    let obs = Env::new(cfg).unwrap().reset(0).unwrap();
    let frame = obs.images.static_cam.unwrap();
    assert_eq!(frame.seg.len(), frame.width * frame.height);
    assert!(frame.seg.iter().any(|&id| id != 0));
}

#[test]
fn an_env_moves_into_a_thread_and_runs_there_as_here() {
    fn run(mut env: Env) -> Vec<[f64; 3]> {
        env.reset(3).unwrap();
        (0..5)
            .map(|_| {
                let step = env
                    .step(&Action::Pickup([0.3, -0.2, -0.5, 0.1, 1.0]))
                    .unwrap();
                step.obs.robot.tcp_pos
            })
            .collect()
    }
    let mut cfg = config(SceneKind::Tabletop, TaskKind::Lift);
    cfg.render.gripper_camera = true;
    let mut env = Env::new(cfg.clone()).unwrap();
    let counted = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let counter = counted.clone();
    env.set_observer(Some(Box::new(move |_| {
        counter.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    })));
    let there = std::thread::spawn(move || run(env)).join().unwrap();
    assert_eq!(there, run(Env::new(cfg).unwrap()));
    assert_eq!(counted.load(std::sync::atomic::Ordering::Relaxed), 5);
}

#[test]
fn a_layout_with_no_room_is_replaced_by_a_seed_derived_from_the_reset_seed() {
    let mut cfg = config(SceneKind::Tabletop, TaskKind::Play);
    cfg.scene.objects = "all".into();
    cfg.scene.n_objects = 7;
    cfg.scene.region = [0.40, 0.62, -0.16, 0.16];
    cfg.scene.settle_steps = 10;
    let mut env = Env::new(cfg.clone()).unwrap();
    let replaced = (0..40u64)
        .find_map(|seed| {
            env.reset(seed).ok()?;
            let used = env.scene_seed().unwrap();
            (used != seed).then_some((seed, used))
        })
        .expect("no reset in 40 seeds needed another layout: crowd the region more");
    let (seed, used) = replaced;
    assert!(
        (1..8).any(|k| layout_seed(seed, k) == used),
        "{used} is not derived from {seed}"
    );
    // The replacement is a plain function of the seed: the same in a fresh env, and the
    // scene is the one its derived seed builds.
    let mut fresh = Env::new(cfg).unwrap();
    let first = fresh.reset(seed).unwrap();
    assert_eq!(fresh.scene_seed(), Some(used));
    assert_eq!(first, fresh.reset(used).unwrap());
    assert_eq!(env.reset(seed).unwrap(), first);
}

#[test]
fn targets_are_clipped_to_the_workspace_box() {
    let mut cfg = config(SceneKind::Tabletop, TaskKind::Play);
    cfg.action_mode = Some(ActionMode::Pickup);
    let mut env = Env::new(cfg).unwrap();
    env.reset(0).unwrap();
    let mut clipped = false;
    for _ in 0..30 {
        let step = env
            .step(&Action::Pickup([0.0, 0.0, 1.0, 0.0, 1.0]))
            .unwrap();
        clipped |= step.info.motion.clipped;
        assert!(step.obs.robot.tcp_pos[2] <= 0.60 + 1e-9);
    }
    assert!(clipped);
}

#[test]
fn physics_rates_must_divide() {
    let mut cfg = config(SceneKind::Tabletop, TaskKind::Play);
    cfg.physics.physics_hz = 250.0;
    assert!(matches!(Env::new(cfg), Err(EnvError::Config(_))));
}

#[test]
fn domain_randomisation_is_seeded_and_changes_the_images() {
    let mut cfg = config(SceneKind::Tabletop, TaskKind::Play);
    cfg.render.static_camera = true;
    let plain = Env::new(cfg.clone())
        .unwrap()
        .reset(4)
        .unwrap()
        .images
        .static_cam
        .unwrap();
    cfg.render.randomization.object_color_jitter = 60.0;
    cfg.render.randomization.table_color_jitter = 40.0;
    cfg.render.randomization.light_dir_jitter_deg = 20.0;
    cfg.render.randomization.camera_translation_jitter_mm = 5.0;
    let mut env = Env::new(cfg).unwrap();
    let first = env.reset(4).unwrap().images.static_cam.unwrap();
    let again = env.reset(4).unwrap().images.static_cam.unwrap();
    let other = env.reset(5).unwrap().images.static_cam.unwrap();
    assert_eq!(first.rgb, again.rgb, "same seed, same randomisation");
    assert_ne!(first.rgb, plain.rgb, "randomisation changed nothing");
    assert_ne!(first.rgb, other.rgb);
}

#[test]
fn a_bin_scene_keeps_its_objects_out_of_the_bin_and_objects_dropped_in_count_as_inside() {
    use vapo_sim::math::pose_xy_yaw;
    use vapo_sim::tidy::BinConfig;
    use vapo_sim::world::{PhysicsConfig, World};

    let mut cfg = config(SceneKind::Tabletop, TaskKind::Lift);
    cfg.scene.bin = Some(BinConfig::default());
    let mut env = Env::new(cfg).unwrap();
    env.reset(3).unwrap();
    let world = env.world().unwrap();
    let bin = *world.bin().expect("the scene has its bin");
    assert_eq!(world.objects_on_table(), (0..5).collect::<Vec<_>>());
    for i in 0..5 {
        let centre = world.object_pose(i) * world.objects()[i].spec.centre_of_mass();
        assert!(
            !bin.covers(&centre) && !world.object_in_bin(i),
            "object {i}"
        );
    }

    let pool = objects::select("marker,hammer_1").unwrap();
    let mut world = World::new(
        PhysicsConfig::default(),
        vapo_sim::robot::kinematics::HOME_Q,
    )
    .unwrap();
    world.add_bin(&bin).unwrap();
    assert!(world.add_bin(&bin).is_err(), "a second bin is refused");
    let above_bin = pose_xy_yaw(bin.pose[0], bin.pose[1], 0.15, 0.3);
    world.add_object(pool[0].clone(), &above_bin).unwrap();
    world
        .add_object(pool[1].clone(), &pose_xy_yaw(0.45, 0.15, 0.001, 0.0))
        .unwrap();
    world.settle(720);
    assert!(world.object_in_bin(0), "the marker dropped into the bin");
    assert!(!world.object_in_bin(1));
    assert_eq!(world.objects_on_table(), [1]);
}

#[test]
fn scenes_without_a_bin_serialise_as_before_and_bad_bins_are_named() {
    let default = vapo_sim::scene::SceneConfig::default();
    let table = toml::Table::try_from(&default).unwrap();
    assert!(!table.contains_key("bin"), "{table}");
    let mut cfg = config(SceneKind::Tabletop, TaskKind::Lift);
    cfg.scene.bin = Some(vapo_sim::tidy::BinConfig {
        size: [0.3, 0.3, -0.1],
        ..Default::default()
    });
    let error = Env::new(cfg).err().unwrap().to_string();
    assert!(error.contains("scene.bin.size[2]"), "{error}");
}

#[test]
fn continuing_a_scene_after_a_lift_keeps_the_world_and_allows_new_steps() {
    let mut cfg = config(SceneKind::Tabletop, TaskKind::Lift);
    cfg.action_mode = Some(ActionMode::Absolute);
    let mut env = Env::new(cfg).unwrap();
    assert!(matches!(env.continue_scene(), Err(EnvError::NotReset)));
    let obs = env.reset(2).unwrap();
    let mut high = obs.robot.tcp_pose();
    high.translation.vector.z = 0.3;
    let close = Action::Absolute {
        tcp: high,
        close_gripper: true,
    };
    assert!(env.step(&close).unwrap().terminated);
    assert!(matches!(env.step(&close), Err(EnvError::EpisodeOver)));
    let before: Vec<Iso> = (0..5)
        .map(|i| env.world().unwrap().object_pose(i))
        .collect();
    let obs = env.continue_scene().unwrap();
    assert_eq!(env.steps(), 0);
    assert!(obs.robot.gripper_closed);
    let after: Vec<Iso> = (0..5)
        .map(|i| env.world().unwrap().object_pose(i))
        .collect();
    assert_eq!(before, after);
    let open = Action::Absolute {
        tcp: high,
        close_gripper: false,
    };
    let step = env.step(&open).unwrap();
    assert!(!step.terminated && !step.obs.robot.gripper_closed);
}

/// A closed hand driven down and into the closed drawer's front, above the handle (the way a
/// learnt policy found to "open" it): the drawer stays shut. A kinematic hand let into the
/// drawer box would squeeze it against the cabinet, and the solver would shoot it out along
/// its slide to the stop. A sliding hand (`control.slide`) is stopped the same way.
#[test]
fn a_hand_pushed_into_the_drawer_front_does_not_open_it() {
    let mut cfg = config(SceneKind::Drawer, TaskKind::Drawer);
    cfg.action_mode = Some(ActionMode::Absolute);
    cfg.max_steps = 200;
    for (seed, slide) in (0..3).flat_map(|seed| [(seed, false), (seed, true)]) {
        cfg.control.slide = slide;
        let mut env = Env::new(cfg.clone()).unwrap();
        let obs = env.reset(seed).unwrap();
        let world = env.world().unwrap();
        let handle = world.drawer_pose().unwrap() * world.drawer().unwrap().handle_centre;
        let mut tcp = obs.robot.tcp_pose();
        tcp.translation.vector = handle.coords + Vector3::new(0.0, 0.0, 0.06);
        let mut opening: f64 = 0.0;
        for step in 0..40 {
            if step >= 10 {
                // 2 cm a step towards the cabinet and 2 cm down, as a relative action's most.
                tcp.translation.vector += Vector3::new(0.02, 0.0, -0.02);
            }
            let done = env
                .step(&Action::Absolute {
                    tcp,
                    close_gripper: true,
                })
                .unwrap();
            opening = opening.max(env.world().unwrap().drawer_opening());
            if done.terminated || done.truncated {
                break;
            }
        }
        assert!(
            opening < 0.02,
            "seed {seed}, slide {slide}: the drawer opened {opening:.3} m"
        );
    }
}

/// A pull that also presses down and pitches a little, as a learnt policy's pull does: with
/// `control.slide` the drawer stops only the part of the motion into it and opens to its
/// success; without, the hand stops dead once it presses on the drawer.
#[test]
fn a_pull_that_presses_down_opens_the_drawer_only_when_the_hand_slides() {
    let mut openings = Vec::new();
    for slide in [false, true] {
        let mut cfg = config(SceneKind::Drawer, TaskKind::Drawer);
        cfg.action_mode = Some(ActionMode::Absolute);
        cfg.max_steps = 200;
        cfg.control.slide = slide;
        let mut env = Env::new(cfg).unwrap();
        let obs = env.reset(0).unwrap();
        let (grasp, yaw, pull_dir) = oracle::drawer_grasp(
            env.world().unwrap(),
            tcp_yaw(&obs.robot.tcp_pose().rotation),
        )
        .unwrap();
        let at =
            |offset: f64| Iso::from_parts((grasp + Vector3::z() * offset).into(), top_down(yaw));
        for (tcp, close_gripper, steps) in [
            (at(0.08), false, 30),
            (at(0.0), false, 20),
            (at(0.0), true, 12),
        ] {
            for _ in 0..steps {
                env.step(&Action::Absolute { tcp, close_gripper }).unwrap();
            }
        }
        assert!(
            env.world().unwrap().handle_in_grip(),
            "slide {slide}: the handle is not held"
        );
        for _ in 0..20 {
            let mut tcp = env.world().unwrap().tcp_pose();
            tcp.translation.vector += pull_dir * 0.02 - Vector3::z() * 0.004;
            tcp.rotation = UnitQuaternion::from_euler_angles(0.0, 0.005, 0.0) * tcp.rotation;
            let step = env
                .step(&Action::Absolute {
                    tcp,
                    close_gripper: true,
                })
                .unwrap();
            if step.terminated || step.truncated {
                break;
            }
        }
        openings.push(env.world().unwrap().drawer_opening());
    }
    assert!(
        openings[0] < 0.08,
        "without sliding the drawer opened {:.3} m",
        openings[0]
    );
    assert!(
        openings[1] >= 0.15,
        "sliding, the drawer opened only {:.3} m",
        openings[1]
    );
}

/// Whatever the hand does at the drawer (from just above the handle, seeded random relative
/// actions at full scale, each held for a few steps, the gripper shutting and opening at
/// random), the drawer opens no faster than the hand moves, with or without sliding: a
/// kinematic hand let into the drawer box would have the solver shoot it out along its slide
/// (a learnt policy found such a way in 6 steps, opening it 16 cm in one).
#[test]
fn the_drawer_never_opens_faster_than_the_hand_moves() {
    use rand::{Rng, SeedableRng};
    for slide in [false, true] {
        let mut cfg = config(SceneKind::Drawer, TaskKind::Drawer);
        cfg.max_steps = 400;
        cfg.control.slide = slide;
        let max_rel_pos = cfg.control.max_rel_pos;
        let mut env = Env::new(cfg).unwrap();
        for seed in 0..6 {
            let obs = env.reset(seed).unwrap();
            let world = env.world().unwrap();
            let handle = world.drawer_pose().unwrap() * world.drawer().unwrap().handle_centre;
            let above = Iso::from_parts(
                (handle.coords + Vector3::new(0.0, 0.0, 0.03)).into(),
                obs.robot.tcp_pose().rotation,
            );
            for _ in 0..30 {
                let go = Action::Absolute {
                    tcp: above,
                    close_gripper: false,
                };
                env.step_scripted(&go).unwrap();
            }
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let mut action = [0.0; 7];
            let mut opening = env.world().unwrap().drawer_opening();
            for step in 0..300 {
                if step % 4 == 0 {
                    action = std::array::from_fn(|_| if rng.random_bool(0.5) { 1.0 } else { -1.0 });
                }
                let done = env.step(&Action::Relative(action)).unwrap();
                let now = env.world().unwrap().drawer_opening();
                assert!(
                    now - opening <= 1.5 * max_rel_pos,
                    "slide {slide}, seed {seed}, step {step}: the drawer opened {:.3} m in one step",
                    now - opening
                );
                opening = now;
                if done.terminated || done.truncated {
                    break;
                }
            }
        }
    }
}
