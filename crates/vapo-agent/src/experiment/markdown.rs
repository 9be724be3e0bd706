//! `DIR/report.md`: every claim's figures beside the paper's, the tables, the curves, the
//! stages' wall times and the commands that rerun it.

use std::path::Path;

use super::report::{line, object_table_markdown, or_dash, table, Spread};
use super::{DrawerResult, ExperimentConfig, LiftResult, Summary, ZeroShotResult};
use crate::curve_stats::SpeedUp;
use crate::experiment::report::{Comparison, MethodResult};
use crate::task::Method;

/// The report of a finished run.
pub fn report(summary: &Summary, config: &ExperimentConfig) -> String {
    let mut out = String::new();
    line(
        &mut out,
        format!("# vapo experiment {}\n", summary.claim.name()),
    );
    line(
        &mut out,
        format!(
            "Policy seeds {} ({} per method, the same for both); every figure below is computed \
             from the runs in this directory. Spreads are mean [min, max] over seeds.\n",
            config.seeds,
            config.seeds.as_slice().len()
        ),
    );
    for lift in &summary.lift {
        lift_section(&mut out, lift, &summary.out);
    }
    if let Some(zero_shot) = &summary.zero_shot {
        zero_shot_section(&mut out, zero_shot);
    }
    if let Some(drawer) = &summary.drawer {
        drawer_section(&mut out, drawer, &summary.out);
    }
    line(&mut out, "## Stages\n");
    let rows: Vec<Vec<String>> = summary
        .stages
        .iter()
        .map(|row| {
            vec![
                row.name.clone(),
                format!("{:?}", row.record.last).to_lowercase(),
                or_dash(row.record.wall_s, |w| format!("{w:.0}")),
            ]
        })
        .collect();
    table(&mut out, &["stage", "this time", "wall time (s)"], &rows);
    line(
        &mut out,
        "\nA reused stage shows the wall time of the run that made it; an adopted one (made \
         outside the experiment by the single commands) has none recorded.\n",
    );
    line(&mut out, "## Commands\n");
    line(
        &mut out,
        format!(
            "Ran as:\n\n```\n{}\n```\n\nReruns exactly (every setting is in experiment.toml; \
             up-to-date stages are reused):\n\n```\n{}\n```",
            summary.command, summary.rerun
        ),
    );
    out
}

fn spread(value: &Option<Spread>, decimals: usize) -> String {
    or_dash(value.as_ref(), |s| s.text(decimals))
}

fn per_seed(values: &[u64]) -> String {
    let texts: Vec<String> = values.iter().map(u64::to_string).collect();
    texts.join(", ")
}

fn relative(path: &Path, base: &Path) -> String {
    path.strip_prefix(base)
        .unwrap_or(path)
        .display()
        .to_string()
}

/// The methods side by side; `paper` holds the paper's final success, steps to 0.6 and
/// steps trained; `objects` the lift's object count (None: no objects row).
fn methods_table(
    out: &mut String,
    vapo: &MethodResult,
    local_sac: &MethodResult,
    objects: Option<usize>,
    paper: [String; 3],
) {
    let pooled = |m: &MethodResult| {
        or_dash(m.pooled.as_ref(), |i| {
            format!(
                "{} ({} of {})",
                i.text(2),
                m.pooled_counts.0,
                m.pooled_counts.1
            )
        })
    };
    let area = |m: &MethodResult| or_dash(m.area.as_ref(), |i| i.text(2));
    let mut rows = vec![
        vec![
            "final evaluation success".to_string(),
            paper[0].clone(),
            spread(&vapo.success, 2),
            spread(&local_sac.success, 2),
        ],
        vec![
            "final evaluation, episodes pooled over seeds (Wilson 95 %)".to_string(),
            "-".into(),
            pooled(vapo),
            pooled(local_sac),
        ],
        vec![
            "mean of each seed's last 3 periodic evaluations".to_string(),
            "-".into(),
            spread(&vapo.last_three, 2),
            spread(&local_sac.last_three, 2),
        ],
        vec![
            "area under the success curve (bootstrap 95 % over seeds)".to_string(),
            "-".into(),
            area(vapo),
            area(local_sac),
        ],
    ];
    if let Some(objects) = objects {
        rows.push(vec![
            format!("objects lifted in the final evaluation, of {objects}"),
            "-".into(),
            spread(&vapo.objects_lifted, 1),
            spread(&local_sac.objects_lifted, 1),
        ]);
    }
    for (i, (v, l)) in vapo.steps_to.iter().zip(&local_sac.steps_to).enumerate() {
        rows.push(vec![
            format!("env steps to evaluation success {}", v.threshold),
            if i == 1 { paper[1].clone() } else { "-".into() },
            v.text(),
            l.text(),
        ]);
    }
    rows.push(vec![
        "env steps trained, per seed".into(),
        paper[2].clone(),
        per_seed(&vapo.steps_trained),
        per_seed(&local_sac.steps_trained),
    ]);
    table(out, &figure_header(), &rows);
}

/// The rank test of each threshold and the paired difference of the areas.
fn comparison_table(
    out: &mut String,
    comparison: &Comparison,
    vapo: &MethodResult,
    local_sac: &MethodResult,
) {
    let steps = |m: &MethodResult, threshold: f64| {
        let Some(to) = m.steps_to.iter().find(|t| t.threshold == threshold) else {
            return "-".to_string();
        };
        let texts: Vec<String> = to
            .per_seed
            .iter()
            .zip(&to.trained)
            .map(|(reached, trained)| reached.map_or(format!(">{trained}"), |s| s.to_string()))
            .collect();
        texts.join(", ")
    };
    let rows: Vec<Vec<String>> = comparison
        .sooner
        .iter()
        .map(|t| {
            vec![
                t.threshold.to_string(),
                steps(vapo, t.threshold),
                steps(local_sac, t.threshold),
                or_dash(t.test.as_ref(), |r| format!("{} of {}", r.u, r.pairs)),
                or_dash(t.test.as_ref(), |r| format!("{:.3}", r.p_one_sided)),
            ]
        })
        .collect();
    table(
        out,
        &[
            "threshold",
            "VAPO, env steps to it per seed",
            "local-SAC",
            "pairs VAPO sooner (U)",
            "one-sided p",
        ],
        &rows,
    );
    line(
        out,
        format!(
            "
`>N`: not reached in the N steps trained (censored). p: the exact Mann-Whitney \
             test that VAPO reaches the threshold sooner. Area under the success curve, VAPO \
             less local-SAC, paired by seed: {}.\n",
            or_dash(comparison.area_difference.as_ref(), |i| i.text(3))
        ),
    );
}

/// The header of a table that sets the paper's figure beside each method's.
fn figure_header() -> [&'static str; 4] {
    [
        "figure",
        "paper",
        Method::Vapo.label(),
        Method::LocalSac.label(),
    ]
}

fn lift_section(out: &mut String, lift: &LiftResult, base: &Path) {
    line(out, format!("## {}\n", lift.claim.name()));
    line(
        out,
        format!(
            "Objects `{}`, {} env steps per run. Paper: {}.\n",
            lift.objects, lift.steps, lift.paper.text
        ),
    );
    let paper = [
        or_dash(lift.paper.vapo_success, |s| format!("{s:.2} (VAPO)")),
        or_dash(lift.paper.steps_to_0_6, |(v, l)| {
            format!("{}k (VAPO), {}k (local-SAC)", v / 1000, l / 1000)
        }),
        "400k".into(),
    ];
    methods_table(
        out,
        &lift.vapo,
        &lift.local_sac,
        Some(lift.per_object.len()),
        paper,
    );
    line(out, "");
    line(
        out,
        format!(
            "VAPO's mean curve over seeds is {}.\n",
            lift.standing.text()
        ),
    );
    comparison_table(out, &lift.comparison, &lift.vapo, &lift.local_sac);
    let paper_ratio = lift.paper.steps_to_0_6.map(|_| (0.6, "4x"));
    speed_up_and_curves(
        out,
        &lift.speed_up,
        paper_ratio,
        &lift.learning_curves,
        base,
    );
    line(out, "Per object, final evaluation, summed over seeds:\n");
    object_table_markdown(out, &lift.per_object, lift.vapo.seeds.len());
    line(out, "");
}

/// Each threshold's speed-up (`paper`: the paper's ratio at one threshold), then the learning
/// curves.
fn speed_up_and_curves(
    out: &mut String,
    speed_up: &[SpeedUp],
    paper: Option<(f64, &str)>,
    curves: &Path,
    base: &Path,
) {
    let rows: Vec<Vec<String>> = speed_up
        .iter()
        .map(|s| {
            let ratio = match paper {
                Some((threshold, ratio)) if s.threshold == threshold => ratio,
                _ => "-",
            };
            vec![s.threshold.to_string(), ratio.into(), s.text.clone()]
        })
        .collect();
    table(
        out,
        &["threshold", "paper", "local-SAC steps / VAPO steps"],
        &rows,
    );
    line(
        out,
        format!("\n![learning curves]({})\n", relative(curves, base)),
    );
}

fn zero_shot_section(out: &mut String, zero_shot: &ZeroShotResult) {
    line(out, "## zero-shot\n");
    line(
        out,
        format!(
            "The lift-seen policies on objects no stage trained on, {} attempts per object; an \
             object counts as lifted when one attempt succeeds. Paper: {} of 15 (VAPO) against \
             {} of 15 (local-SAC).\n",
            zero_shot.attempts, zero_shot.paper.0, zero_shot.paper.1
        ),
    );
    for set in &zero_shot.sets {
        line(
            out,
            format!("### `{}` ({} objects)\n", set.selection, set.objects),
        );
        let rows = vec![
            vec![
                format!("objects lifted, of {}", set.objects),
                format!(
                    "{} / 15 (VAPO), {} / 15 (local-SAC)",
                    zero_shot.paper.0, zero_shot.paper.1
                ),
                spread(&set.vapo.objects_lifted, 1),
                spread(&set.local_sac.objects_lifted, 1),
            ],
            vec![
                "success rate".to_string(),
                "-".into(),
                spread(&set.vapo.success, 2),
                spread(&set.local_sac.success, 2),
            ],
        ];
        table(out, &figure_header(), &rows);
        if let Some(difference) = &set.lifted_difference {
            line(
                out,
                format!(
                    "\nObjects lifted, VAPO less local-SAC, paired by seed (bootstrap 95 % over \
                     seeds): {}.",
                    difference.text(1)
                ),
            );
        }
        line(out, "");
        object_table_markdown(
            out,
            &set.per_object,
            set.vapo.success.as_ref().map_or(0, |s| s.per_seed.len()),
        );
        line(out, "");
    }
}

fn drawer_section(out: &mut String, drawer: &DrawerResult, base: &Path) {
    line(out, "## drawer\n");
    line(
        out,
        format!(
            "{} env steps per run; the final evaluation runs {} drawer scenes of its \
             own, approaching the static camera's most robust centre. Paper: success over 100 \
             episodes {:.2} (VAPO) against {:.2} (local-SAC).\n",
            drawer.steps, drawer.episodes, drawer.paper.0, drawer.paper.1
        ),
    );
    let paper = [
        format!(
            "{:.2} (VAPO), {:.2} (local-SAC)",
            drawer.paper.0, drawer.paper.1
        ),
        "-".into(),
        "-".into(),
    ];
    methods_table(out, &drawer.vapo, &drawer.local_sac, None, paper);
    line(out, "");
    comparison_table(out, &drawer.comparison, &drawer.vapo, &drawer.local_sac);
    speed_up_and_curves(out, &drawer.speed_up, None, &drawer.learning_curves, base);
}
