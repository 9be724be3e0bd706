//! Policy runs side by side, as the experiment reports its own: the runs grouped by method and
//! configuration (runs whose settings differ only in the seed are one group), each group's
//! steps to the evaluation success thresholds over its seeds and its mean curve, and with one
//! group of each method local-SAC's steps over VAPO's and the evaluation points at which
//! VAPO's mean is at or above local-SAC's; one plot with the spread over seeds.
//!
//! Curves are read from the runs' files ([`read_curve`]), so runs still training are compared
//! at their last checkpoints. The mean curves pair the seeds' evaluations by their index:
//! every run must evaluate at the same interval.

use std::path::{Path, PathBuf};

use serde::Serialize;
use vapo_sim::env::TaskKind;

use crate::curve_stats::{
    area_under_curve, bootstrap_mean, mean_curve, sooner_tests, standing, Interval, SpeedUp,
    Standing, StepsToThreshold, ThresholdTest, BOOTSTRAP_SEED, THRESHOLDS,
};
use crate::policy_run::{read_curve, task_name, write_success_curves, EvalPoint, RunCurve};
use crate::task::Method;
use crate::AgentError;

/// The runs of one method under one configuration.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MethodCurves {
    pub method: Method,
    /// The method's label; where the method has more than one configuration among the runs,
    /// followed by the settings in which this one differs from the others:
    /// `VAPO (sac.batch_size=64, sac.hidden_dim=128)`.
    pub label: String,
    pub runs: Vec<PathBuf>,
    pub seeds: Vec<u64>,
    pub steps_trained: Vec<u64>,
    pub steps_to: Vec<StepsToThreshold>,
    /// The mean over seeds of each evaluation all of them have: (mean env step, success).
    pub mean: Vec<(f64, f64)>,
    /// The area under each seed's success curve to the steps its group's shortest run trained
    /// (a share of a curve at 1): the mean over seeds with a bootstrap 95 % interval.
    pub area: Option<Interval>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Comparison {
    pub task: String,
    /// VAPO's groups, then local-SAC's, each in the order of its first run.
    pub methods: Vec<MethodCurves>,
    /// Per threshold, with one group of each method.
    pub speed_up: Vec<SpeedUp>,
    /// Per threshold, with one group of each method: the exact one-sided rank test that VAPO
    /// reaches it sooner, unreached seeds censored.
    pub sooner: Vec<ThresholdTest>,
    /// With one group of each method.
    pub standing: Option<Standing>,
}

/// Compares the runs in `dirs` (one task, one evaluation interval) and, with `plot`, writes
/// their learning curves there as a PNG.
pub fn compare_runs(dirs: &[PathBuf], plot: Option<&Path>) -> Result<Comparison, AgentError> {
    let bad = |reason: String| AgentError::Config {
        field: "runs",
        reason,
    };
    // One run given twice (another spelling, a link) would count as two seeds.
    let mut seen = std::collections::BTreeMap::new();
    for dir in dirs {
        let resolved = dir.canonicalize().unwrap_or_else(|_| dir.clone());
        if let Some(earlier) = seen.insert(resolved, dir) {
            return Err(bad(format!(
                "{} and {} are the same run: give each run once",
                earlier.display(),
                dir.display()
            )));
        }
    }
    let curves = dirs
        .iter()
        .map(|dir| read_curve(dir).map(|curve| (dir.clone(), curve)))
        .collect::<Result<Vec<(PathBuf, RunCurve)>, _>>()?;
    check_comparable(&curves)?;
    let (_, first) = &curves[0];
    let groups = groups(&curves);
    let methods: Vec<MethodCurves> = groups
        .iter()
        .map(|(method, label, runs)| method_curves(*method, label.clone(), runs))
        .collect();
    let (speed_up, sooner, standing) = match methods.as_slice() {
        [vapo, local_sac] if vapo.method != local_sac.method => (
            vapo.steps_to
                .iter()
                .zip(&local_sac.steps_to)
                .map(|(v, l)| SpeedUp::new(v, l))
                .collect(),
            sooner_tests(&vapo.steps_to, &local_sac.steps_to),
            Some(standing(&vapo.mean, &local_sac.mean)),
        ),
        _ => (Vec::new(), Vec::new(), None),
    };
    if let Some(path) = plot {
        plot_curves(path, first.task, &groups)?;
    }
    Ok(Comparison {
        task: task_name(first.task).to_string(),
        methods,
        speed_up,
        sooner,
        standing,
    })
}

/// Runs pool into one figure only when they were trained to one protocol: one task and
/// evaluation interval, the same lift objects, evaluation episodes and target source; each
/// has a checkpoint to read.
fn check_comparable(curves: &[(PathBuf, RunCurve)]) -> Result<(), AgentError> {
    let bad = |reason: String| AgentError::Config {
        field: "runs",
        reason,
    };
    let Some((first_dir, first)) = curves.first() else {
        return Err(bad("no run to compare".into()));
    };
    for (dir, curve) in curves {
        if curve.steps == 0 {
            return Err(bad(format!(
                "{} has no checkpoint yet (0 env steps trained): train it further, or leave it \
                 out",
                dir.display()
            )));
        }
    }
    let describe = |c: &RunCurve| {
        [
            format!("the {} task", task_name(c.task)),
            format!("evaluated every {} steps", c.eval_every_steps),
            c.objects
                .as_ref()
                .map_or("no lift objects".into(), |o| format!("objects {o}")),
            format!(
                "{} evaluation episodes per object",
                c.eval_episodes_per_object
            ),
        ]
    };
    let expected = describe(first);
    for (dir, curve) in &curves[1..] {
        let found = describe(curve);
        if let Some((a, b)) = found.iter().zip(&expected).find(|(a, b)| a != b) {
            return Err(bad(format!(
                "{} has {a}, {} has {b}: compare runs of one task and one protocol, trained \
                 and evaluated alike",
                dir.display(),
                first_dir.display(),
            )));
        }
    }
    Ok(())
}

/// A method, a group's label ([`MethodCurves::label`]) and its runs.
type Group<'a> = (Method, String, Vec<&'a (PathBuf, RunCurve)>);

/// The runs grouped by method (VAPO's first) and, within a method, by settings, each group
/// labelled by what sets it apart from the method's other groups.
fn groups(curves: &[(PathBuf, RunCurve)]) -> Vec<Group<'_>> {
    let mut out = Vec::new();
    for method in [Method::Vapo, Method::LocalSac] {
        let mut configurations: Vec<Vec<&(PathBuf, RunCurve)>> = Vec::new();
        for run in curves.iter().filter(|(_, c)| c.method == method) {
            match configurations
                .iter_mut()
                .find(|group| group[0].1.settings == run.1.settings)
            {
                Some(group) => group.push(run),
                None => configurations.push(vec![run]),
            }
        }
        let differing: Vec<&String> = match configurations.first() {
            Some(first) if configurations.len() > 1 => {
                let first = &first[0].1.settings;
                let mut keys: Vec<&String> = configurations
                    .iter()
                    .flat_map(|group| group[0].1.settings.keys())
                    .filter(|key| {
                        configurations
                            .iter()
                            .any(|group| group[0].1.settings.get(*key) != first.get(*key))
                    })
                    .collect();
                keys.sort();
                keys.dedup();
                keys
            }
            _ => Vec::new(),
        };
        for runs in configurations {
            let settings = &runs[0].1.settings;
            let label = if differing.is_empty() {
                method.label().to_string()
            } else {
                let values: Vec<String> = differing
                    .iter()
                    .map(|key| {
                        let value = settings.get(*key).map_or("unset", String::as_str);
                        format!("{key}={value}")
                    })
                    .collect();
                format!("{} ({})", method.label(), values.join(", "))
            };
            out.push((method, label, runs));
        }
    }
    out
}

fn method_curves(method: Method, label: String, runs: &[&(PathBuf, RunCurve)]) -> MethodCurves {
    let with_steps: Vec<_> = runs
        .iter()
        .map(|(_, c)| (c.evals.clone(), c.steps))
        .collect();
    let mean = mean_curve(
        &runs
            .iter()
            .map(|(_, c)| c.evals.as_slice())
            .collect::<Vec<_>>(),
    );
    let budget = runs.iter().map(|(_, c)| c.steps).min().unwrap_or(0);
    let areas: Vec<f64> = runs
        .iter()
        .filter_map(|(_, c)| area_under_curve(&c.evals, budget))
        .collect();
    MethodCurves {
        area: bootstrap_mean(&areas, BOOTSTRAP_SEED),
        method,
        label,
        runs: runs.iter().map(|(dir, _)| dir.clone()).collect(),
        seeds: runs.iter().map(|(_, c)| c.seed).collect(),
        steps_trained: runs.iter().map(|(_, c)| c.steps).collect(),
        steps_to: THRESHOLDS
            .iter()
            .map(|&t| StepsToThreshold::new(t, &with_steps))
            .collect(),
        mean,
    }
}

fn plot_curves(path: &Path, task: TaskKind, groups: &[Group<'_>]) -> Result<(), AgentError> {
    let series: Vec<(&str, Vec<&[EvalPoint]>)> = groups
        .iter()
        .map(|(_, label, runs)| {
            let seeds = runs.iter().map(|(_, c)| c.evals.as_slice()).collect();
            (label.as_str(), seeds)
        })
        .collect();
    write_success_curves(
        path,
        &format!("{}: evaluation success", task_name(task)),
        &series,
    )
    .map_err(|reason| AgentError::Checkpoint {
        path: path.to_path_buf(),
        reason,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(method: Method, seed: u64, rates: &[f64]) -> (PathBuf, RunCurve) {
        let evals: Vec<EvalPoint> = rates
            .iter()
            .enumerate()
            .map(|(i, &success_rate)| EvalPoint {
                step: 1000 * i as u64 + seed,
                episode: i as u64,
                success_rate,
                approach_failures: 0,
            })
            .collect();
        let curve = RunCurve {
            method,
            seed,
            task: TaskKind::Lift,
            eval_every_steps: 1000,
            objects: Some("seen".into()),
            eval_episodes_per_object: 1,
            settings: [("method".to_string(), format!("{method:?}"))].into(),
            steps: 1000 * rates.len() as u64,
            evals,
        };
        (PathBuf::from(format!("{}-{seed}", method.label())), curve)
    }

    #[test]
    fn seeds_are_averaged_by_evaluation_and_vapo_is_placed_against_local_sac_point_by_point() {
        let curves = [
            run(Method::Vapo, 0, &[0.0, 0.75, 0.5, 0.75]),
            run(Method::Vapo, 1, &[0.0, 0.25, 0.5]),
            run(Method::LocalSac, 0, &[0.0, 0.0, 0.5, 0.75]),
            run(Method::LocalSac, 1, &[0.0, 0.25, 0.75, 0.75]),
        ];
        let methods: Vec<MethodCurves> = groups(&curves)
            .iter()
            .map(|(method, label, runs)| method_curves(*method, label.clone(), runs))
            .collect();
        let [vapo, local_sac] = methods.as_slice() else {
            panic!("{methods:?}")
        };
        assert_eq!(
            (vapo.label.as_str(), local_sac.label.as_str()),
            ("VAPO", "local-SAC")
        );
        // Up to the shortest seed's evaluations, at the seeds' mean step.
        assert_eq!(vapo.mean, [(0.5, 0.0), (1000.5, 0.5), (2000.5, 0.5)]);
        assert_eq!(vapo.seeds, [0, 1]);
        assert_eq!(vapo.steps_trained, [4000, 3000]);
        // 0.5 first at 1 000 and 2 001 (VAPO), 2 000 and 2 001 (local-SAC).
        assert_eq!(vapo.steps_to[0].mean, Some(1500.5));
        assert_eq!(local_sac.steps_to[0].mean, Some(2000.5));
        // 0.5 first at 1 000 and 2 001 against 2 000 and 2 001: VAPO sooner in 2.5 of 4 pairs.
        let sooner = sooner_tests(&vapo.steps_to, &local_sac.steps_to);
        assert_eq!(
            sooner[0].test.as_ref().map(|t| (t.u, t.pairs)),
            Some((2.5, 4))
        );
        // Areas to 3 000 steps, the shortest VAPO run's: 1 625 / 3 000 and 999.5 / 2 999.
        let area = vapo.area.unwrap().value;
        assert!(
            (area - (1625.0 / 3000.0 + 999.5 / 2999.0) / 2.0).abs() < 1e-9,
            "{area}"
        );
        let standing = standing(&vapo.mean, &local_sac.mean);
        assert_eq!((standing.points, standing.at_or_above), (3, 2));
        assert_eq!(standing.behind, [(2000.5, 0.5, 0.625)]);
        assert_eq!(
            standing.text(),
            "at or above local-SAC's at 2 of 3 evaluations; behind at 2000 (0.50 against 0.62)"
        );
        assert!(groups(&curves[..2])
            .iter()
            .all(|(method, ..)| *method == Method::Vapo));
    }

    #[test]
    fn runs_that_differ_in_more_than_the_seed_are_separate_groups_named_by_the_difference() {
        let with = |seed, hidden: &str, batch: &str| {
            let mut run = run(Method::Vapo, seed, &[0.0, 0.5]);
            run.1
                .settings
                .insert("sac.hidden_dim".into(), hidden.into());
            run.1.settings.insert("sac.batch_size".into(), batch.into());
            run.1.settings.insert("sac.gamma".into(), "0.99".into());
            run
        };
        let curves = [
            with(0, "256", "128"),
            with(1, "128", "64"),
            with(2, "256", "128"),
            with(3, "128", "128"),
            run(Method::LocalSac, 0, &[0.0, 0.25]),
        ];
        let groups = groups(&curves);
        let summary: Vec<(&str, Vec<u64>)> = groups
            .iter()
            .map(|(_, label, runs)| (label.as_str(), runs.iter().map(|(_, c)| c.seed).collect()))
            .collect();
        assert_eq!(
            summary,
            [
                ("VAPO (sac.batch_size=128, sac.hidden_dim=256)", vec![0, 2]),
                ("VAPO (sac.batch_size=64, sac.hidden_dim=128)", vec![1]),
                ("VAPO (sac.batch_size=128, sac.hidden_dim=128)", vec![3]),
                ("local-SAC", vec![0]),
            ]
        );
    }

    #[test]
    fn no_runs_and_a_missing_run_are_refused_by_name() {
        assert!(matches!(
            compare_runs(&[], None),
            Err(AgentError::Config { field: "runs", .. })
        ));
        let missing = [PathBuf::from("/nonexistent/vapo-run")];
        let error = compare_runs(&missing, None).unwrap_err();
        assert!(error.to_string().contains("run.json"), "{error}");
    }

    #[test]
    fn one_run_given_twice_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let run = dir.path().join("run");
        std::fs::create_dir(&run).unwrap();
        let spellings = [
            run.clone(),
            dir.path().join("run/"),
            dir.path().join("./run"),
        ];
        let error = compare_runs(&spellings, None).unwrap_err().to_string();
        assert!(error.contains("are the same run"), "{error}");
    }

    #[test]
    fn runs_of_other_objects_or_episodes_or_untrained_are_not_pooled() {
        let base = || run(Method::Vapo, 0, &[0.0, 0.5]);
        assert!(check_comparable(&[base(), run(Method::LocalSac, 1, &[0.5])]).is_ok());
        let mut unseen = run(Method::LocalSac, 1, &[0.5]);
        unseen.1.objects = Some("unseen".into());
        let mut episodes = run(Method::Vapo, 1, &[0.5]);
        episodes.1.eval_episodes_per_object = 3;
        let mut untrained = run(Method::Vapo, 3, &[]);
        untrained.1.steps = 0;
        for (other, named) in [
            (unseen, "objects unseen"),
            (episodes, "3 evaluation episodes per object"),
            (untrained, "no checkpoint yet"),
        ] {
            let error = check_comparable(&[base(), other]).unwrap_err().to_string();
            assert!(error.contains(named), "{error}");
        }
    }
}
