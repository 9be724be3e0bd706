//! What an experiment reports, computed from its runs: success over seeds, the env steps each
//! method needs to first reach an evaluation success threshold and their ratio, per-object
//! tables, and the Markdown report.

use std::fmt::Write as _;

use serde::Serialize;

use crate::curve_stats::{
    area_under_curve, bootstrap_mean, paired_differences, sooner_tests, wilson, Interval,
    StepsToThreshold, ThresholdTest, BOOTSTRAP_SEED, THRESHOLDS,
};
use crate::eval::EvalReport;
use crate::policy_run::EvalPoint;
use crate::task::Method;

/// Mean, lowest and highest of a figure over seeds.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Spread {
    pub mean: f64,
    pub min: f64,
    pub max: f64,
    pub per_seed: Vec<f64>,
}

impl Spread {
    /// None without values.
    pub fn of(values: &[f64]) -> Option<Self> {
        if values.is_empty() {
            return None;
        }
        Some(Self {
            mean: values.iter().sum::<f64>() / values.len() as f64,
            min: values.iter().copied().fold(f64::INFINITY, f64::min),
            max: values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            per_seed: values.to_vec(),
        })
    }

    /// `0.55 [0.50, 0.60]`, or the value alone for one seed.
    pub fn text(&self, decimals: usize) -> String {
        if self.per_seed.len() == 1 {
            format!("{:.decimals$}", self.mean)
        } else {
            format!(
                "{:.decimals$} [{:.decimals$}, {:.decimals$}]",
                self.mean, self.min, self.max
            )
        }
    }
}

/// One method on one claim.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MethodResult {
    pub method: Method,
    pub seeds: Vec<u64>,
    /// Env steps each seed trained.
    pub steps_trained: Vec<u64>,
    /// The final evaluation's success rate.
    pub success: Option<Spread>,
    /// The final evaluations' episodes pooled over seeds: the success rate with its Wilson
    /// 95 % interval, and (successes, episodes).
    pub pooled: Option<Interval>,
    pub pooled_counts: (usize, usize),
    /// Per seed, the mean of its last three periodic evaluations: what a run ends with, less
    /// at the mercy of one evaluation than its last checkpoint.
    pub last_three: Option<Spread>,
    /// The area under each seed's success curve to the budget, as a share of a curve at 1
    /// throughout ([`area_under_curve`]): mean over seeds with a bootstrap 95 % interval.
    pub area: Option<Interval>,
    pub area_per_seed: Vec<f64>,
    /// Objects lifted at least once in the final evaluation.
    pub objects_lifted: Option<Spread>,
    pub steps_to: Vec<StepsToThreshold>,
    /// Each seed's periodic evaluations (the learning curve).
    pub curves: Vec<Vec<EvalPoint>>,
}

impl MethodResult {
    /// From each seed's periodic evaluations, trained steps and final evaluation; `budget`
    /// is the env steps each run was to train.
    pub fn new(
        method: Method,
        seeds: Vec<(u64, Vec<EvalPoint>, u64, EvalReport)>,
        budget: u64,
    ) -> Self {
        let curves: Vec<(Vec<EvalPoint>, u64)> = seeds
            .iter()
            .map(|(_, evals, trained, _)| (evals.clone(), *trained))
            .collect();
        let finals: Vec<&EvalReport> = seeds.iter().map(|(.., report)| report).collect();
        let pooled_counts = finals
            .iter()
            .fold((0, 0), |(k, n), r| (k + r.successes, n + r.episodes));
        let last_three: Vec<f64> = curves
            .iter()
            .filter(|(evals, _)| !evals.is_empty())
            .map(|(evals, _)| {
                let tail = &evals[evals.len().saturating_sub(3)..];
                tail.iter().map(|e| e.success_rate).sum::<f64>() / tail.len() as f64
            })
            .collect();
        let area_per_seed: Vec<f64> = curves
            .iter()
            .filter_map(|(evals, _)| area_under_curve(evals, budget))
            .collect();
        Self {
            method,
            seeds: seeds.iter().map(|(seed, ..)| *seed).collect(),
            steps_trained: curves.iter().map(|(_, t)| *t).collect(),
            success: Spread::of(&finals.iter().map(|r| r.success_rate).collect::<Vec<_>>()),
            pooled: wilson(pooled_counts.0, pooled_counts.1),
            pooled_counts,
            last_three: Spread::of(&last_three),
            area: bootstrap_mean(&area_per_seed, BOOTSTRAP_SEED),
            area_per_seed,
            objects_lifted: Spread::of(
                &finals
                    .iter()
                    .map(|r| r.objects_lifted as f64)
                    .collect::<Vec<_>>(),
            ),
            steps_to: THRESHOLDS
                .iter()
                .map(|&t| StepsToThreshold::new(t, &curves))
                .collect(),
            curves: curves.into_iter().map(|(evals, _)| evals).collect(),
        }
    }
}

/// The two methods tested against each other, paired by seed.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Comparison {
    /// Per threshold, the exact one-sided rank test that VAPO reaches it in fewer env steps
    /// than local-SAC, a seed that never reached it censored at its budget.
    pub sooner: Vec<ThresholdTest>,
    /// VAPO's area under the success curve less local-SAC's, seed by seed, with a bootstrap
    /// 95 % interval over the seed pairs.
    pub area_difference: Option<Interval>,
}

impl Comparison {
    pub fn new(vapo: &MethodResult, local_sac: &MethodResult) -> Self {
        let sooner = sooner_tests(&vapo.steps_to, &local_sac.steps_to);
        let by_seed = |m: &MethodResult| {
            m.seeds
                .iter()
                .copied()
                .zip(m.area_per_seed.iter().copied())
                .collect::<Vec<_>>()
        };
        let differences = paired_differences(by_seed(vapo), by_seed(local_sac));
        Self {
            sooner,
            area_difference: bootstrap_mean(&differences, BOOTSTRAP_SEED),
        }
    }
}

/// How one object fared with one method, over seeds.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ObjectRow {
    pub object: String,
    /// Per method: (successes, episodes, seeds that lifted it at least once).
    pub vapo: (usize, usize, usize),
    pub local_sac: (usize, usize, usize),
}

/// Per-object rows of two methods' evaluations (each a report per seed), in the first
/// report's object order.
pub fn object_table(vapo: &[&EvalReport], local_sac: &[&EvalReport]) -> Vec<ObjectRow> {
    let names: Vec<String> = vapo
        .iter()
        .chain(local_sac)
        .flat_map(|r| r.per_object.iter().map(|o| o.name.clone()))
        .fold(Vec::new(), |mut names, name| {
            if !names.contains(&name) {
                names.push(name);
            }
            names
        });
    let tally = |reports: &[&EvalReport], name: &str| {
        let mut cell = (0, 0, 0);
        for object in reports
            .iter()
            .flat_map(|r| r.per_object.iter().filter(|o| o.name == name))
        {
            cell.0 += object.successes;
            cell.1 += object.episodes;
            cell.2 += usize::from(object.successes > 0);
        }
        cell
    };
    names
        .into_iter()
        .map(|name| ObjectRow {
            vapo: tally(vapo, &name),
            local_sac: tally(local_sac, &name),
            object: name,
        })
        .collect()
}

/// A Markdown table.
pub fn table(out: &mut String, header: &[&str], rows: &[Vec<String>]) {
    let line = |cells: &[String]| format!("| {} |\n", cells.join(" | "));
    out.push_str(&line(
        &header.iter().map(|h| h.to_string()).collect::<Vec<_>>(),
    ));
    out.push_str(&line(&vec!["---".to_string(); header.len()]));
    for row in rows {
        out.push_str(&line(row));
    }
}

/// The per-object table of two methods, as Markdown.
pub fn object_table_markdown(out: &mut String, rows: &[ObjectRow], seeds: usize) {
    let cell = |(successes, episodes, lifted): (usize, usize, usize)| {
        format!("{successes}/{episodes} ({lifted} of {seeds} seeds)")
    };
    let rows: Vec<Vec<String>> = rows
        .iter()
        .map(|r| vec![r.object.clone(), cell(r.vapo), cell(r.local_sac)])
        .collect();
    table(
        out,
        &["object", "VAPO successes", "local-SAC successes"],
        &rows,
    );
}

/// `value` as text, or `-`.
pub fn or_dash<T>(value: Option<T>, show: impl Fn(T) -> String) -> String {
    value.map_or("-".into(), show)
}

/// A line of the report.
pub fn line(out: &mut String, text: impl AsRef<str>) {
    let _ = writeln!(out, "{}", text.as_ref());
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::ObjectResult;

    fn curve(points: &[(u64, f64)]) -> Vec<EvalPoint> {
        points
            .iter()
            .map(|&(step, success_rate)| EvalPoint {
                step,
                episode: 0,
                success_rate,
                approach_failures: 0,
            })
            .collect()
    }

    fn report(per_object: &[(&str, usize, usize)]) -> EvalReport {
        let per_object: Vec<ObjectResult> = per_object
            .iter()
            .map(|&(name, successes, episodes)| ObjectResult {
                name: name.into(),
                episodes,
                successes,
                approach_failures: 0,
            })
            .collect();
        let episodes = per_object.iter().map(|o| o.episodes).sum();
        let successes = per_object.iter().map(|o| o.successes).sum();
        EvalReport {
            episodes,
            successes,
            success_rate: successes as f64 / episodes as f64,
            approach_failures: 0,
            objects_lifted: per_object.iter().filter(|o| o.successes > 0).count(),
            per_object,
        }
    }

    #[test]
    fn the_object_table_sums_successes_and_counts_the_seeds_that_lift_each_object() {
        let (a, b) = (
            report(&[("mug", 2, 3), ("pan", 0, 3)]),
            report(&[("mug", 0, 3), ("pan", 1, 3)]),
        );
        let c = report(&[("mug", 3, 3), ("pan", 0, 3)]);
        let rows = object_table(&[&a, &b], &[&c]);
        assert_eq!(rows[0].object, "mug");
        assert_eq!(rows[0].vapo, (2, 6, 1));
        assert_eq!(rows[0].local_sac, (3, 3, 1));
        assert_eq!(rows[1].vapo, (1, 6, 1));
        assert_eq!(rows[1].local_sac, (0, 3, 0));

        let method = MethodResult::new(
            Method::Vapo,
            vec![
                (0, curve(&[(0, 0.0), (100, 0.5)]), 120, a),
                (1, curve(&[(0, 0.0), (100, 0.2)]), 130, b),
            ],
            100,
        );
        let success = method.success.unwrap();
        assert_eq!((success.min, success.max), (1.0 / 6.0, 2.0 / 6.0));
        assert_eq!(method.objects_lifted.unwrap().mean, 1.0);
        assert_eq!(method.steps_to[0].per_seed, vec![Some(100), None]);
        assert_eq!(method.steps_trained, vec![120, 130]);
        // Pooled: 3 of 12 episodes; the areas are a quarter and a tenth of the budget's.
        assert_eq!(method.pooled_counts, (3, 12));
        assert_eq!(method.pooled.unwrap().value, 0.25);
        assert_eq!(method.area_per_seed, vec![0.25, 0.1]);
        assert_eq!(method.last_three.unwrap().per_seed, vec![0.25, 0.1]);
    }

    #[test]
    fn the_comparison_pairs_seeds_and_tests_each_threshold() {
        let (a, b) = (report(&[("mug", 1, 2)]), report(&[("mug", 0, 2)]));
        let run = |seed, curve_points: &[(u64, f64)], r: &EvalReport| {
            (seed, curve(curve_points), 100, r.clone())
        };
        let vapo = MethodResult::new(
            Method::Vapo,
            vec![
                run(3, &[(0, 0.0), (50, 0.6), (100, 0.6)], &a),
                run(4, &[(0, 0.0), (50, 0.5), (100, 0.7)], &a),
            ],
            100,
        );
        let local_sac = MethodResult::new(
            Method::LocalSac,
            vec![
                run(4, &[(0, 0.0), (50, 0.0), (100, 0.5)], &b),
                run(3, &[(0, 0.0), (50, 0.0), (100, 0.0)], &b),
            ],
            100,
        );
        let comparison = Comparison::new(&vapo, &local_sac);
        // At 0.5: VAPO's 50, 50 against local-SAC's 100 and a censored seed.
        let at_half = comparison.sooner[0].test.as_ref().unwrap();
        assert_eq!(at_half.u, 4.0);
        assert!((at_half.p_one_sided - 1.0 / 6.0).abs() < 1e-12);
        // Seed 3: 0.45 - 0.0; seed 4: 0.425 - 0.125.
        let difference = comparison.area_difference.unwrap();
        assert!(
            (difference.value - (0.45 + 0.3) / 2.0).abs() < 1e-12,
            "{difference:?}"
        );
        assert!(difference.low >= 0.3 - 1e-12 && difference.high <= 0.45 + 1e-12);
    }
}
