//! The learning-curve PNG of one or more runs.

use super::*;

/// Writes evaluation-success curves over env steps as a PNG: for each method, the mean and
/// spread of its seeds' evaluations. A run's own curve, `vapo compare`'s and the experiment's.
pub fn write_success_curves(
    path: &Path,
    title: &str,
    series: &[(&str, Vec<&[EvalPoint]>)],
) -> Result<(), String> {
    let series: Vec<SeedCurves> = series
        .iter()
        .map(|(name, seeds)| SeedCurves {
            name,
            seeds: seeds
                .iter()
                .map(|evals| {
                    evals
                        .iter()
                        .map(|e| (e.step as f64, e.success_rate))
                        .collect()
                })
                .collect(),
        })
        .collect();
    write_seed_curves(
        path,
        title,
        "env steps",
        "success rate",
        (0.0, 1.0),
        &series,
    )
}
