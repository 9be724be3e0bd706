//! The statistics of learning curves over seeds, which `vapo compare` and `vapo experiment`
//! report: the env steps to first reach a success threshold (a seed that never does is
//! censored at its budget) and the ratio of two methods', the mean curve and where one method
//! stands against the other, the area under a curve, Wilson intervals for success counted
//! over episodes, percentile-bootstrap intervals over seeds, and an exact one-sided rank test.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::policy_run::EvalPoint;

/// The normal quantile of a two-sided 95 % interval.
const Z_95: f64 = 1.959_963_984_540_054;

/// Resamples of a bootstrap interval.
pub const BOOTSTRAP_RESAMPLES: usize = 10_000;

/// The seed of every bootstrap of a report, so that a report is the same each time.
pub const BOOTSTRAP_SEED: u64 = 2022;

/// A figure with its 95 % interval.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Interval {
    pub value: f64,
    pub low: f64,
    pub high: f64,
}

impl Interval {
    /// `0.55 [0.50, 0.60]`.
    pub fn text(&self, decimals: usize) -> String {
        format!(
            "{:.decimals$} [{:.decimals$}, {:.decimals$}]",
            self.value, self.low, self.high
        )
    }
}

/// The success rate of `successes` in `n` episodes with its Wilson score interval, which
/// stays inside [0, 1] and keeps its coverage near 0 and 1, where the normal one does not.
pub fn wilson(successes: usize, n: usize) -> Option<Interval> {
    if n == 0 || successes > n {
        return None;
    }
    let (none, all) = (successes == 0, successes == n);
    let (k, n) = (successes as f64, n as f64);
    let p = k / n;
    let z2 = Z_95 * Z_95;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = Z_95 / (1.0 + z2 / n) * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    // At 0 and at n the bound is 0 (or 1) exactly; rounding would leave it a hair off.
    Some(Interval {
        value: p,
        low: if none { 0.0 } else { (centre - half).max(0.0) },
        high: if all { 1.0 } else { (centre + half).min(1.0) },
    })
}

/// The mean of `values` with a percentile-bootstrap 95 % interval over them (resampling
/// seeds); the resamples follow `seed`, so the interval is the same on every run.
pub fn bootstrap_mean(values: &[f64], seed: u64) -> Option<Interval> {
    if values.is_empty() {
        return None;
    }
    let mean = |v: &mut dyn Iterator<Item = f64>| v.sum::<f64>() / values.len() as f64;
    let value = mean(&mut values.iter().copied());
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut means: Vec<f64> = (0..BOOTSTRAP_RESAMPLES)
        .map(|_| mean(&mut (0..values.len()).map(|_| values[rng.random_range(0..values.len())])))
        .collect();
    means.sort_by(f64::total_cmp);
    let at = |q: f64| means[((q * (means.len() - 1) as f64).round()) as usize];
    Some(Interval {
        value,
        low: at(0.025),
        high: at(0.975),
    })
}

/// `a`'s figure less `b`'s for every seed both have, in seed order: the pairs a paired
/// bootstrap resamples.
pub fn paired_differences(
    a: impl IntoIterator<Item = (u64, f64)>,
    b: impl IntoIterator<Item = (u64, f64)>,
) -> Vec<f64> {
    let b: std::collections::BTreeMap<u64, f64> = b.into_iter().collect();
    let a: std::collections::BTreeMap<u64, f64> = a.into_iter().collect();
    a.iter()
        .filter_map(|(seed, v)| b.get(seed).map(|l| v - l))
        .collect()
}

/// The area under a learning curve to `budget` env steps, as a share of the area of a curve
/// at 1 throughout: the trapezoids between evaluation points, the last point held to the
/// budget. A run that learns sooner has the larger area at the same final success.
pub fn area_under_curve(curve: &[EvalPoint], budget: u64) -> Option<f64> {
    let points: Vec<(f64, f64)> = curve
        .iter()
        .filter(|p| p.step <= budget)
        .map(|p| (p.step as f64, p.success_rate))
        .collect();
    if budget == 0 || points.is_empty() {
        return None;
    }
    let mut area: f64 = points
        .windows(2)
        .map(|w| (w[1].0 - w[0].0) * (w[0].1 + w[1].1) / 2.0)
        .sum();
    let (last_step, last) = points[points.len() - 1];
    area += (budget as f64 - last_step) * last;
    Some(area / (budget as f64 - points[0].0).max(1.0))
}

/// The exact one-sided Mann-Whitney test that `a`'s values tend to be lower than `b`'s
/// ("reached sooner"). `None` is a censored value, above every reached one and tied with
/// the other censored ones (every run of a comparison trains the same budget). Ties count a
/// half. The p-value is the share of the splits of the pooled values into groups of `a`'s and
/// `b`'s sizes whose U is at least the observed one: exact, so valid for 5 seeds against 5.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RankTest {
    /// Pairs (a, b) with a below b, ties a half.
    pub u: f64,
    /// Of `a.len() * b.len()` pairs.
    pub pairs: usize,
    pub p_one_sided: f64,
}

/// One threshold's rank test that VAPO reaches it sooner.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ThresholdTest {
    pub threshold: f64,
    pub test: Option<RankTest>,
}

/// For each threshold, the exact one-sided rank test that `vapo`'s seeds reach it in fewer env
/// steps than `local_sac`'s, unreached seeds censored.
pub fn sooner_tests(
    vapo: &[StepsToThreshold],
    local_sac: &[StepsToThreshold],
) -> Vec<ThresholdTest> {
    vapo.iter()
        .zip(local_sac)
        .map(|(v, l)| ThresholdTest {
            threshold: v.threshold,
            test: rank_test_lower(&v.per_seed, &l.per_seed),
        })
        .collect()
}

/// Above this many splits the test is not enumerated.
const MAX_SPLITS: u64 = 5_000_000;

pub fn rank_test_lower(a: &[Option<u64>], b: &[Option<u64>]) -> Option<RankTest> {
    if a.is_empty() || b.is_empty() {
        return None;
    }
    let splits = binomial((a.len() + b.len()) as u64, a.len() as u64)?;
    if splits > MAX_SPLITS {
        return None;
    }
    // Censored values as +infinity; Option's own order puts None first.
    let key = |v: &Option<u64>| v.map_or(f64::INFINITY, |s| s as f64);
    let u_of = |a: &[f64], b: &[f64]| -> f64 {
        a.iter()
            .flat_map(|x| b.iter().map(move |y| (x, y)))
            .map(|(x, y)| match x.partial_cmp(y) {
                Some(std::cmp::Ordering::Less) => 1.0,
                Some(std::cmp::Ordering::Equal) => 0.5,
                _ => 0.0,
            })
            .sum()
    };
    let (a_values, b_values): (Vec<f64>, Vec<f64>) =
        (a.iter().map(key).collect(), b.iter().map(key).collect());
    let observed = u_of(&a_values, &b_values);
    let pooled: Vec<f64> = a_values.iter().chain(&b_values).copied().collect();
    let (mut at_least, mut total) = (0u64, 0u64);
    for_each_subset(pooled.len(), a.len(), &mut |chosen| {
        let (mut x, mut y) = (Vec::new(), Vec::new());
        for (i, v) in pooled.iter().enumerate() {
            if chosen[i] {
                x.push(*v)
            } else {
                y.push(*v)
            }
        }
        total += 1;
        // U takes half-integer values: compare with a margin far below a half.
        if u_of(&x, &y) >= observed - 1e-9 {
            at_least += 1;
        }
    });
    Some(RankTest {
        u: observed,
        pairs: a.len() * b.len(),
        p_one_sided: at_least as f64 / total as f64,
    })
}

fn binomial(n: u64, k: u64) -> Option<u64> {
    (0..k.min(n - k)).try_fold(1u64, |acc, i| acc.checked_mul(n - i).map(|v| v / (i + 1)))
}

/// Calls `f` with every choice of `k` of `n` items (a mask).
fn for_each_subset(n: usize, k: usize, f: &mut dyn FnMut(&[bool])) {
    fn recurse(i: usize, left: usize, mask: &mut Vec<bool>, f: &mut dyn FnMut(&[bool])) {
        if left == 0 {
            f(mask);
            return;
        }
        if mask.len() - i < left {
            return;
        }
        mask[i] = true;
        recurse(i + 1, left - 1, mask, f);
        mask[i] = false;
        recurse(i + 1, left, mask, f);
    }
    let mut mask = vec![false; n];
    recurse(0, k, &mut mask, f);
}

/// The evaluation success thresholds of the steps-to-threshold figures.
pub const THRESHOLDS: [f64; 2] = [0.5, 0.6];

/// The env step of the first evaluation at or above `threshold`, if any.
pub fn steps_to_threshold(evals: &[EvalPoint], threshold: f64) -> Option<u64> {
    evals
        .iter()
        .find(|e| e.success_rate >= threshold)
        .map(|e| e.step)
}

/// One method's steps to a threshold over its seeds.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StepsToThreshold {
    pub threshold: f64,
    /// Per seed: the step, or None where the seed never reached it.
    pub per_seed: Vec<Option<u64>>,
    /// Per seed: the env steps it trained (an unreached seed needs more than this).
    pub trained: Vec<u64>,
    /// Over the seeds that reached it; None when all reached it is false.
    pub mean: Option<f64>,
    pub reached: usize,
}

impl StepsToThreshold {
    pub fn new(threshold: f64, curves: &[(Vec<EvalPoint>, u64)]) -> Self {
        let per_seed: Vec<Option<u64>> = curves
            .iter()
            .map(|(evals, _)| steps_to_threshold(evals, threshold))
            .collect();
        let reached = per_seed.iter().flatten().count();
        let all = reached == per_seed.len() && reached > 0;
        Self {
            threshold,
            mean: all.then(|| per_seed.iter().flatten().sum::<u64>() as f64 / reached as f64),
            per_seed,
            trained: curves.iter().map(|(_, trained)| *trained).collect(),
            reached,
        }
    }

    /// The mean over seeds where an unreached seed counts its trained steps: a lower bound of
    /// the true mean.
    fn lower_bound(&self) -> Option<f64> {
        if self.per_seed.is_empty() {
            return None;
        }
        let sum: u64 = self
            .per_seed
            .iter()
            .zip(&self.trained)
            .map(|(reached, trained)| reached.unwrap_or(*trained))
            .sum();
        Some(sum as f64 / self.per_seed.len() as f64)
    }

    pub fn text(&self) -> String {
        let n = self.per_seed.len();
        match self.mean {
            Some(mean) => format!("{mean:.0} (all {n} seeds)"),
            None if self.reached == 0 => format!(
                "not reached (within {} steps)",
                self.trained.iter().max().copied().unwrap_or(0)
            ),
            None => format!("not reached by {} of {n} seeds", n - self.reached),
        }
    }
}

/// local-SAC's steps to a threshold over VAPO's.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SpeedUp {
    pub threshold: f64,
    /// Both methods reached it in every seed: the ratio of their means.
    pub ratio: Option<f64>,
    /// VAPO reached it in every seed, local-SAC not: local-SAC's unreached seeds counted at
    /// their trained steps, so the true ratio is at least this.
    pub at_least: Option<f64>,
    pub text: String,
}

impl SpeedUp {
    pub fn new(vapo: &StepsToThreshold, local_sac: &StepsToThreshold) -> Self {
        let threshold = vapo.threshold;
        let (ratio, at_least, text) = match (vapo.mean, local_sac.mean) {
            (Some(v), Some(l)) if v > 0.0 => (Some(l / v), None, format!("{:.2}x", l / v)),
            (Some(v), None) if v > 0.0 => {
                let bound = local_sac.lower_bound().map(|l| l / v);
                let text = bound.map_or("not reached by local-SAC".into(), |b| {
                    format!("at least {b:.2}x (local-SAC not reached in every seed)")
                });
                (None, bound, text)
            }
            (Some(_), _) => (None, None, "VAPO reached it at step 0: no ratio".into()),
            (None, _) => (
                None,
                None,
                "none: VAPO did not reach it in every seed".into(),
            ),
        };
        Self {
            threshold,
            ratio,
            at_least,
            text,
        }
    }
}

/// VAPO's mean curve against local-SAC's, at the evaluations both have.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Standing {
    pub points: usize,
    pub at_or_above: usize,
    /// Where VAPO's mean is below: (local-SAC's mean env step, VAPO's, local-SAC's success).
    pub behind: Vec<(f64, f64, f64)>,
}

impl Standing {
    /// `at or above local-SAC's at 14 of 16 evaluations; behind at 8003 (0.40 against 0.47)`.
    pub fn text(&self) -> String {
        let behind: Vec<String> = self
            .behind
            .iter()
            .map(|(step, vapo, local)| format!("{step:.0} ({vapo:.2} against {local:.2})"))
            .collect();
        let mut text = format!(
            "at or above local-SAC's at {} of {} evaluations",
            self.at_or_above, self.points
        );
        if !behind.is_empty() {
            text.push_str(&format!("; behind at {}", behind.join(", ")));
        }
        text
    }
}

/// The mean over seeds of each evaluation every seed has: (mean env step, mean success).
pub fn mean_curve(seeds: &[&[EvalPoint]]) -> Vec<(f64, f64)> {
    let common = seeds.iter().map(|evals| evals.len()).min().unwrap_or(0);
    let n = seeds.len() as f64;
    (0..common)
        .map(|i| {
            let (step, success) = seeds.iter().fold((0.0, 0.0), |(s, r), evals| {
                (s + evals[i].step as f64, r + evals[i].success_rate)
            });
            (step / n, success / n)
        })
        .collect()
}

/// VAPO's mean curve against local-SAC's, point by point ([`mean_curve`]).
pub fn standing(vapo: &[(f64, f64)], local_sac: &[(f64, f64)]) -> Standing {
    let pairs: Vec<_> = vapo.iter().zip(local_sac).collect();
    let behind: Vec<(f64, f64, f64)> = pairs
        .iter()
        .filter(|((_, v), (_, l))| v < l)
        .map(|((_, v), (step, l))| (*step, *v, *l))
        .collect();
    Standing {
        points: pairs.len(),
        at_or_above: pairs.len() - behind.len(),
        behind,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_intervals_match_the_textbook_values_and_stay_in_zero_to_one() {
        // 117 of 180: 0.650 [0.578, 0.716] (Wilson).
        let i = wilson(117, 180).unwrap();
        assert!((i.value - 0.65).abs() < 1e-12);
        assert!(
            (i.low - 0.5779).abs() < 5e-4 && (i.high - 0.7161).abs() < 5e-4,
            "{i:?}"
        );
        let zero = wilson(0, 30).unwrap();
        assert_eq!(zero.low, 0.0);
        assert!((zero.high - 0.1135).abs() < 5e-4, "{zero:?}");
        let all = wilson(30, 30).unwrap();
        assert_eq!(all.high, 1.0);
        assert!(wilson(0, 0).is_none() && wilson(4, 3).is_none());
    }

    #[test]
    fn a_bootstrap_interval_holds_the_mean_is_seeded_and_narrows_with_agreeing_seeds() {
        let spread = [0.2, 0.4, 0.6, 0.8, 0.5];
        let i = bootstrap_mean(&spread, 7).unwrap();
        assert!((i.value - 0.5).abs() < 1e-12);
        assert!(i.low < 0.5 && i.high > 0.5 && i.low >= 0.2 && i.high <= 0.8);
        assert_eq!(bootstrap_mean(&spread, 7), Some(i));
        let close = bootstrap_mean(&[0.49, 0.5, 0.51, 0.5, 0.5], 7).unwrap();
        assert!(close.high - close.low < (i.high - i.low) / 10.0);
        let one = bootstrap_mean(&[0.3], 1).unwrap();
        assert_eq!((one.low, one.high), (0.3, 0.3));
        assert!(bootstrap_mean(&[], 1).is_none());
    }

    fn curve(points: &[(u64, f64)]) -> Vec<EvalPoint> {
        points
            .iter()
            .map(|&(step, rate)| point(step, rate))
            .collect()
    }

    #[test]
    fn the_first_evaluation_at_or_above_the_threshold_gives_the_steps() {
        let evals = curve(&[(0, 0.0), (2000, 0.4), (4000, 0.6), (6000, 0.5), (8000, 0.7)]);
        assert_eq!(steps_to_threshold(&evals, 0.5), Some(4000));
        assert_eq!(steps_to_threshold(&evals, 0.6), Some(4000));
        assert_eq!(steps_to_threshold(&evals, 0.7), Some(8000));
        assert_eq!(steps_to_threshold(&evals, 0.8), None);
    }

    #[test]
    fn the_ratio_is_given_when_both_reach_and_bounded_when_the_baseline_does_not() {
        let vapo = StepsToThreshold::new(
            0.5,
            &[
                (curve(&[(0, 0.0), (2000, 0.5)]), 6000),
                (curve(&[(0, 0.0), (4000, 0.6)]), 6000),
            ],
        );
        assert_eq!(vapo.mean, Some(3000.0));
        let baseline = StepsToThreshold::new(
            0.5,
            &[
                (curve(&[(0, 0.0), (6000, 0.5)]), 6000),
                (curve(&[(0, 0.0), (12000, 0.55)]), 12000),
            ],
        );
        let speed_up = SpeedUp::new(&vapo, &baseline);
        assert_eq!(speed_up.ratio, Some(3.0));
        assert_eq!(speed_up.text, "3.00x");

        // One baseline seed never reaches it within 12000 steps: at least (6000 + 12000) / 2
        // over 3000.
        let slow = StepsToThreshold::new(
            0.5,
            &[
                (curve(&[(0, 0.0), (6000, 0.5)]), 6000),
                (curve(&[(0, 0.0), (12000, 0.2)]), 12000),
            ],
        );
        assert_eq!((slow.mean, slow.reached), (None, 1));
        assert_eq!(slow.text(), "not reached by 1 of 2 seeds");
        let bounded = SpeedUp::new(&vapo, &slow);
        assert_eq!((bounded.ratio, bounded.at_least), (None, Some(3.0)));
        assert!(
            bounded.text.starts_with("at least 3.00x"),
            "{}",
            bounded.text
        );

        // VAPO itself short of it: no ratio at all.
        let none = StepsToThreshold::new(0.5, &[(curve(&[(0, 0.1), (6000, 0.3)]), 6000)]);
        assert_eq!(none.text(), "not reached (within 6000 steps)");
        let no_ratio = SpeedUp::new(&none, &baseline);
        assert_eq!((no_ratio.ratio, no_ratio.at_least), (None, None));
        assert!(no_ratio.text.contains("VAPO did not reach"));
    }

    fn point(step: u64, success_rate: f64) -> EvalPoint {
        EvalPoint {
            step,
            episode: 0,
            success_rate,
            approach_failures: 0,
        }
    }

    #[test]
    fn the_area_under_a_curve_rewards_learning_sooner() {
        let late = [point(0, 0.0), point(50, 0.0), point(100, 1.0)];
        let soon = [point(0, 0.0), point(50, 1.0), point(100, 1.0)];
        assert!((area_under_curve(&late, 100).unwrap() - 0.25).abs() < 1e-12);
        assert!((area_under_curve(&soon, 100).unwrap() - 0.75).abs() < 1e-12);
        // The last point is held to the budget; points past it are left out.
        let held = [point(0, 0.0), point(50, 1.0)];
        assert!((area_under_curve(&held, 100).unwrap() - 0.75).abs() < 1e-12);
        assert!((area_under_curve(&soon, 50).unwrap() - 0.5).abs() < 1e-12);
        assert!(area_under_curve(&[], 100).is_none());
    }

    #[test]
    fn the_rank_test_is_exact_counts_censored_seeds_last_and_ties_a_half() {
        // 5 against 5, every a below every b: the one most extreme split of 252.
        let a: Vec<Option<u64>> = [1, 2, 3, 4, 5].map(Some).to_vec();
        let b: Vec<Option<u64>> = [6, 7, 8, 9, 10].map(Some).to_vec();
        let t = rank_test_lower(&a, &b).unwrap();
        assert_eq!((t.u, t.pairs), (25.0, 25));
        assert!((t.p_one_sided - 1.0 / 252.0).abs() < 1e-12);
        // The other way round, every split is at least as extreme.
        assert_eq!(rank_test_lower(&b, &a).unwrap().p_one_sided, 1.0);
        // 2 against 2 can do no better than 1/6.
        let t = rank_test_lower(&[Some(1), Some(2)], &[Some(3), Some(4)]).unwrap();
        assert!((t.p_one_sided - 1.0 / 6.0).abs() < 1e-12);
        // A censored seed ranks after every reached one, and two censored ones tie.
        let t = rank_test_lower(&[Some(9_000), None], &[None, None]).unwrap();
        assert_eq!(t.u, 2.0 + 0.5 + 0.5);
        let t = rank_test_lower(&[Some(30_000)], &[None]).unwrap();
        assert_eq!(t.u, 1.0);
        assert!(rank_test_lower(&[], &[Some(1)]).is_none());
    }
}
