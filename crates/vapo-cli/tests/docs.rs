//! docs/cli.md against the binary: a section per command, and in it a table of exactly the
//! flags that the command's `--help` lists; the settings tables against the configs; the
//! confirmation's committed runs (docs/results) as the binary reads them.

mod common;

use std::collections::{BTreeMap, BTreeSet};

use common::vapo;
use vapo_agent::experiment::{ExperimentConfig, GivenModels};
use vapo_agent::policy_run::PolicyConfig;
use vapo_sim::control::ActionMode;
use vapo_sim::tidy::BinConfig;

/// `vapo ARGS --help`.
fn help(args: &[&str]) -> String {
    let mut args = args.to_vec();
    args.push("--help");
    String::from_utf8(vapo(&args).stdout).expect("help is UTF-8")
}

/// The lines of the `title:` section of a help text: up to the next unindented line (the long
/// help, which clap prints when an option has a long description, puts blank lines between
/// options).
fn section<'a>(help: &'a str, title: &str) -> Vec<&'a str> {
    help.lines()
        .skip_while(|line| *line != title)
        .skip(1)
        .take_while(|line| line.is_empty() || line.starts_with(' '))
        .collect()
}

/// The subcommands a help text lists (without clap's own `help`).
fn subcommands(help: &str) -> Vec<String> {
    section(help, "Commands:")
        .into_iter()
        .filter(|line| line.starts_with("  ") && !line.starts_with("   "))
        .filter_map(|line| line.split_whitespace().next())
        .filter(|name| *name != "help")
        .map(str::to_string)
        .collect()
}

/// The long flags a help text lists (without `--help` and `--version`): clap indents a flag
/// line by 2 spaces (`  -j, --json`) or 6 (`      --joints <JOINTS>`), its help further.
fn flags(help: &str) -> BTreeSet<String> {
    section(help, "Options:")
        .into_iter()
        .filter_map(|line| {
            let long = match line.strip_prefix("  -") {
                Some(short) if !short.starts_with('-') => short.split_once(", ")?.1,
                _ => line
                    .strip_prefix("      ")
                    .filter(|l| l.starts_with("--"))?,
            };
            let name = long.strip_prefix("--")?.split([' ', '=', '<']).next()?;
            Some(format!("--{name}"))
        })
        .filter(|flag| flag != "--help" && flag != "--version")
        .collect()
}

/// Every leaf command (`sim fk`, `demo`, ...) with the flags of its help.
fn commands() -> BTreeMap<String, BTreeSet<String>> {
    let mut leaves = BTreeMap::new();
    let mut pending: Vec<Vec<String>> = subcommands(&help(&[]))
        .into_iter()
        .map(|c| vec![c])
        .collect();
    while let Some(command) = pending.pop() {
        let args: Vec<&str> = command.iter().map(String::as_str).collect();
        let text = help(&args);
        let children = subcommands(&text);
        if children.is_empty() {
            leaves.insert(command.join(" "), flags(&text));
        } else {
            pending.extend(children.into_iter().map(|child| {
                let mut path = command.clone();
                path.push(child);
                path
            }));
        }
    }
    leaves
}

/// docs/cli.md's sections (`## vapo COMMAND`) with the flags of their tables (rows that start
/// with `` | `--flag ``).
fn documented() -> BTreeMap<String, BTreeSet<String>> {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/cli.md"))
        .expect("docs/cli.md");
    let mut sections: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let mut current = None;
    for line in text.lines() {
        if let Some(command) = line.strip_prefix("## vapo ") {
            current = Some(command.trim().to_string());
            sections.entry(command.trim().to_string()).or_default();
        } else if line.starts_with("## ") {
            current = None;
        } else if let (Some(command), Some(row)) = (&current, line.strip_prefix("| `--")) {
            let name = row.split([' ', '`', '=']).next().unwrap_or_default();
            sections
                .get_mut(command)
                .expect("a section")
                .insert(format!("--{name}"));
        }
    }
    sections
}

#[test]
fn the_help_parser_reads_flags_and_subcommands() {
    let text = "Usage: vapo x\n\nCommands:\n  fk      forward\n          kinematics\n  help  Print\n\n\
                Options:\n      --joints <JOINTS>\n          the joints, as\n          --joints 1,2\n\n\
                \x20 -j, --json\n  -h, --help\n\nExamples:\n      --not-a-flag\n";
    assert_eq!(subcommands(text), ["fk"]);
    assert_eq!(
        flags(text),
        BTreeSet::from(["--joints".to_string(), "--json".to_string()])
    );
}

#[test]
fn docs_cli_md_lists_every_command_with_exactly_its_flags() {
    let (binary, doc) = (commands(), documented());
    assert!(
        binary.contains_key("sim fk") && binary.contains_key("demo"),
        "{binary:?}"
    );
    let missing: Vec<&String> = binary.keys().filter(|c| !doc.contains_key(*c)).collect();
    assert!(
        missing.is_empty(),
        "docs/cli.md has no section for {missing:?}"
    );
    let unknown: Vec<&String> = doc.keys().filter(|c| !binary.contains_key(*c)).collect();
    assert!(
        unknown.is_empty(),
        "docs/cli.md documents commands vapo lacks: {unknown:?}"
    );
    for (command, flags) in &binary {
        let listed = &doc[command];
        let undocumented: Vec<&String> = flags.difference(listed).collect();
        let stale: Vec<&String> = listed.difference(flags).collect();
        assert!(
            undocumented.is_empty() && stale.is_empty(),
            "vapo {command}: flags missing from docs/cli.md {undocumented:?}, flags docs/cli.md \
             lists that `vapo {command} --help` does not {stale:?}"
        );
    }
}

/// The dotted keys of `table` under `prefix`, an array counting as one value.
fn dotted_keys(prefix: &str, table: &toml::Table, keys: &mut BTreeSet<String>) {
    for (key, value) in table {
        let key = match prefix {
            "" => key.clone(),
            _ => format!("{prefix}.{key}"),
        };
        match value {
            toml::Value::Table(inner) => dotted_keys(&key, inner, keys),
            _ => {
                keys.insert(key);
            }
        }
    }
}

/// The keys in the first column of the table of `heading`'s section of `doc`.
fn table_keys(doc: &str, heading: &str) -> BTreeSet<String> {
    doc.lines()
        .skip_while(|line| *line != heading)
        .skip(1)
        .take_while(|line| !line.starts_with("## "))
        .filter_map(|line| Some(line.strip_prefix("| `")?.split_once('`')?.0.to_string()))
        .collect()
}

#[test]
fn docs_agent_md_lists_every_policy_setting_and_no_other() {
    // The settings unset by default, set so that their keys are written.
    let mut config = PolicyConfig {
        objects: Some("seen".into()),
        ..PolicyConfig::default()
    };
    config.env.action_mode = Some(ActionMode::Pickup);
    config.env.scene.bin = Some(BinConfig::default());
    config.sac.target_entropy = Some(-5.0);
    let mut keys = BTreeSet::new();
    dotted_keys("", &toml::Table::try_from(&config).unwrap(), &mut keys);
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/agent.md"))
        .unwrap();
    let documented = table_keys(&doc, "## Every setting of a policy run");
    let missing: Vec<_> = keys.difference(&documented).collect();
    let unknown: Vec<_> = documented.difference(&keys).collect();
    assert!(
        missing.is_empty() && unknown.is_empty(),
        "docs/agent.md's table misses {missing:?} and lists {unknown:?}, which no policy run has"
    );
}

#[test]
fn docs_experiment_md_lists_every_experiment_setting_and_no_other() {
    // Unset by default: set, so that its keys are written.
    let config = ExperimentConfig {
        lift_models: Some(GivenModels {
            static_model: "static".into(),
            gripper_model: "gripper".into(),
        }),
        ..ExperimentConfig::default()
    };
    let mut keys = BTreeSet::new();
    dotted_keys("", &toml::Table::try_from(&config).unwrap(), &mut keys);
    let doc = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../docs/experiment.md"
    ))
    .unwrap();
    let documented = table_keys(&doc, "## Every setting");
    // `KEY.*` stands for every key below KEY, of which there must be one.
    let (stages, exact): (BTreeSet<_>, BTreeSet<_>) =
        documented.iter().partition(|key| key.ends_with(".*"));
    let prefixes: Vec<String> = stages
        .iter()
        .map(|k| k.trim_end_matches('*').to_string())
        .collect();
    let missing: Vec<_> = keys
        .iter()
        .filter(|key| !exact.contains(key) && !prefixes.iter().any(|p| key.starts_with(p)))
        .collect();
    let unknown: Vec<_> = exact
        .iter()
        .filter(|key| !keys.contains(**key))
        .chain(stages.iter().filter(|stage| {
            let prefix = stage.trim_end_matches('*');
            !keys.iter().any(|key| key.starts_with(prefix))
        }))
        .collect();
    assert!(
        missing.is_empty() && unknown.is_empty(),
        "docs/experiment.md's table misses {missing:?} and lists {unknown:?}, which no experiment has"
    );
}

/// Each confirmation batch's committed runs are read by `vapo compare`, which finds in them the
/// steps to each threshold that the batch's report recorded: the records stay readable, and
/// their checksums hold, whatever the configs have become since.
#[test]
fn the_confirmation_runs_in_docs_results_read_back_as_their_report_recorded() {
    let results = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/results");
    for batch in ["confirm-lift-seen", "confirm-lift-unseen"] {
        let dir = results.join(batch);
        let mut runs: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.join("run.json").is_file())
            .map(|p| p.display().to_string())
            .collect();
        runs.sort();
        assert_eq!(runs.len(), 10, "{batch}: {runs:?}");
        let args: Vec<&str> = ["compare"]
            .into_iter()
            .chain(runs.iter().map(String::as_str))
            .chain(["--json"])
            .collect();
        let compared = common::last_json(&vapo(&args));
        let summary: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.join("summary.json")).unwrap()).unwrap();
        let claim = &summary["lift"][0];
        for (method, key) in [("vapo", "vapo"), ("local-sac", "local_sac")] {
            let group = compared["methods"]
                .as_array()
                .unwrap()
                .iter()
                .find(|g| g["method"] == method)
                .unwrap_or_else(|| panic!("{batch}: no {method} group"));
            assert_eq!(
                group["steps_to"], claim[key]["steps_to"],
                "{batch} {method}"
            );
        }
    }
}
