//! Stage reuse: what each stage's own output records, compared with what the experiment
//! would run, plus the identity of its inputs.
//!
//! Every stage writes into a directory (or file) of its own and records there the settings it
//! ran with (the play manifest, the labels' split.json, an affordance run's run.json and
//! checkpoint.json, a policy run's run.json and metrics). `DIR/stages.json` adds, per stage, a
//! SHA-256 of its inputs' records and of its own, and its wall time. A stage is reused when its
//! recorded settings equal the experiment's and its inputs are those it was made from; it is
//! continued when it is the same run stopped short (a collection, an affordance run with fewer
//! epochs, a policy run with fewer steps); otherwise it is removed and run again, and so,
//! through the changed identity of its output, is every stage after it. An output that took
//! more than a minute to make (or whose making time is not known) is only removed when the
//! user allows it ([`Reruns`]); else the experiment stops, naming it. An output that
//! `stages.json` does not know (made by hand with the single commands, or linked into
//! `DIR`) is adopted when its settings and recorded inputs match.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::ExperimentError;

pub const STAGES_FILE: &str = "stages.json";

/// What happened to a stage in the latest invocation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Action {
    /// Run from nothing.
    Ran,
    /// An earlier output of other settings or inputs was removed and the stage run again.
    Reran,
    /// An interrupted or shorter run of the same settings was continued.
    Continued,
    /// Its output was up to date.
    Reused,
    /// An output the records did not know (made by the single commands, or linked into
    /// `DIR`) matched the experiment's settings and was kept; how long it took is not known.
    Adopted,
}

/// `stages.json`: one entry per stage.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StageRecord {
    /// SHA-256 of the inputs' records.
    pub input: String,
    /// SHA-256 of the stage's own records.
    pub output: String,
    /// Seconds the stage has run in all (a continued stage adds its time); none for an
    /// adopted output.
    pub wall_s: Option<f64>,
    pub last: Action,
}

/// The state of a stage's output against what the experiment would run.
#[derive(Clone, Debug, PartialEq)]
pub enum Found {
    Missing,
    /// Same settings, finished.
    Complete,
    /// Same settings, stopped short: continue it.
    Short,
    /// Other settings (the reason is reported).
    Different(String),
}

/// The stage records of an experiment directory, saved after every stage.
pub struct Records {
    path: PathBuf,
    pub stages: BTreeMap<String, StageRecord>,
}

impl Records {
    pub fn open(dir: &Path) -> Result<Self, ExperimentError> {
        let path = dir.join(STAGES_FILE);
        let stages = if path.exists() {
            read_json(&path)?
        } else {
            BTreeMap::new()
        };
        Ok(Self { path, stages })
    }

    pub fn save(&self) -> Result<(), ExperimentError> {
        write_json(&self.path, &self.stages)
    }
}

/// What one stage needs from the runner.
pub struct Stage<'a> {
    pub name: String,
    /// Its output directory or file.
    pub output: PathBuf,
    /// The fingerprints of its inputs.
    pub inputs: Vec<String>,
    /// Its output's recorded settings against the experiment's.
    pub check: Box<dyn FnOnce() -> Result<Found, ExperimentError> + 'a>,
    /// Runs it; `true` continues the output there, `false` starts from nothing.
    pub run: Box<dyn FnOnce(bool) -> Result<(), ExperimentError> + Send + 'a>,
    /// The record files whose hash is the output's identity.
    pub identity: Vec<PathBuf>,
}

/// What a stage came to.
pub struct Outcome {
    pub fingerprint: String,
    pub action: Action,
    /// Why an earlier output was not kept.
    pub reason: Option<String>,
}

/// Wall time above which a stage's output is only removed when the user says so.
pub const KEPT_AFTER_S: f64 = 60.0;

/// Which out-of-date outputs that took longer than [`KEPT_AFTER_S`] to make (or whose time is
/// not known) may be removed and made again.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Reruns {
    /// Stage names, or a prefix of them ending before a `/` (`lift-seen` names every stage of
    /// the claim).
    pub stages: Vec<String>,
    /// Every stage.
    pub all: bool,
}

impl Reruns {
    pub fn allows(&self, stage: &str) -> bool {
        self.all
            || self.stages.iter().any(|s| {
                let s = s.trim_end_matches('/');
                stage == s || stage.strip_prefix(s).is_some_and(|r| r.starts_with('/'))
            })
    }
}

/// A stage that would be removed and made again without leave: its name and why.
#[derive(Clone, Debug, PartialEq)]
pub struct Refusal {
    pub stage: String,
    pub reason: String,
    /// Seconds it took to make, when known.
    pub wall_s: Option<f64>,
}

/// A stage checked against the records: what it comes to, before anything runs.
pub struct Decided<'a> {
    pub name: String,
    pub output: PathBuf,
    pub identity: Vec<PathBuf>,
    pub action: Action,
    /// Why an earlier output is not kept.
    pub reason: Option<String>,
    input: String,
    known: Option<StageRecord>,
    run: Box<dyn FnOnce(bool) -> Result<(), ExperimentError> + Send + 'a>,
}

/// Checks `stage` against its record and `reruns`: a removal `reruns` does not allow goes
/// into `refused` (nothing runs while any is there), and an out-of-date output reached
/// through a link is an error.
pub fn decide<'a>(
    records: &Records,
    stage: Stage<'a>,
    reruns: &Reruns,
    refused: &mut Vec<Refusal>,
) -> Result<Decided<'a>, ExperimentError> {
    let input = hash_strings(&stage.inputs);
    let known = records.stages.get(&stage.name).cloned();
    let inputs_changed = known.as_ref().is_some_and(|k| k.input != input);
    let found = (stage.check)()?;
    let (action, reason) = match found {
        Found::Complete if known.is_none() => (Action::Adopted, None),
        Found::Complete if !inputs_changed => (Action::Reused, None),
        Found::Short if !inputs_changed => (Action::Continued, None),
        Found::Missing => (Action::Ran, None),
        Found::Different(reason) => (Action::Reran, Some(reason)),
        Found::Complete | Found::Short => (
            Action::Reran,
            Some("its inputs changed since it ran".to_string()),
        ),
    };
    if action == Action::Reran {
        let why = reason.clone().unwrap_or_default();
        if is_link(&stage.output) {
            return Err(ExperimentError::Record {
                path: stage.output,
                reason: format!(
                    "is a link to data of other settings than the experiment's ({why}): \
                     remove the link, or set the experiment's settings to the data's"
                ),
            });
        }
        let wall_s = known.as_ref().and_then(|k| k.wall_s);
        let quick = wall_s.is_some_and(|w| w <= KEPT_AFTER_S);
        if holds_work(&stage.output)? && !quick && !reruns.allows(&stage.name) {
            refused.push(Refusal {
                stage: stage.name.clone(),
                reason: why,
                wall_s,
            });
        }
    }
    Ok(Decided {
        name: stage.name,
        output: stage.output,
        identity: stage.identity,
        action,
        reason,
        input,
        known,
        run: stage.run,
    })
}

impl Decided<'_> {
    /// Whether its output is up to date as it lies.
    pub fn up_to_date(&self) -> bool {
        matches!(self.action, Action::Reused | Action::Adopted)
    }
}

/// Leaves decided stages that are not up to date to be made by other processes (the single
/// `vapo` commands): removes each one's out-of-date output (a shorter run of the same
/// settings is kept, to be continued) and its record, so that the experiment adopts what
/// those commands make. `decided` must hold no refusal.
pub fn hand_out(records: &mut Records, decided: &[&Decided]) -> Result<(), ExperimentError> {
    for stage in decided.iter().filter(|d| !d.up_to_date()) {
        if stage.action == Action::Reran {
            remove_output(&stage.output)?;
        }
        records.stages.remove(&stage.name);
    }
    records.save()
}

/// Decides every stage of `stages` (whose outputs must not depend on each other), runs those
/// that need it with at most `jobs` at once, and records them in order; `started` is told of
/// each as it is reused or begins. Every stage is checked before any runs: when one would
/// remove an output `reruns` does not allow, or one reached through a link, none runs and
/// the error names them. After a failure no further stage starts; those that finished are
/// recorded, and the first failure in order is returned.
pub fn run_stages(
    records: &mut Records,
    stages: Vec<Stage>,
    jobs: usize,
    reruns: &Reruns,
    started: &(dyn Fn(&str, Action, Option<&str>) + Sync),
) -> Result<Vec<Outcome>, ExperimentError> {
    let mut refused = Vec::new();
    let decided = stages
        .into_iter()
        .map(|stage| decide(records, stage, reruns, &mut refused))
        .collect::<Result<Vec<_>, _>>()?;
    if !refused.is_empty() {
        return Err(ExperimentError::WouldRerun(refused));
    }
    let mut planned = Vec::with_capacity(decided.len());
    let mut work = Vec::new();
    for (index, stage) in decided.into_iter().enumerate() {
        let up_to_date = stage.up_to_date();
        let Decided {
            name,
            output,
            identity,
            action,
            reason,
            input,
            known,
            run,
        } = stage;
        if up_to_date {
            started(&name, action, reason.as_deref());
        } else {
            let (name, why) = (name.clone(), reason.clone());
            work.push((index, move || {
                // Told when it begins, not when queued behind `jobs` others.
                started(&name, action, why.as_deref());
                let began = std::time::Instant::now();
                if action == Action::Reran {
                    remove_output(&output)?;
                }
                run(action == Action::Continued)?;
                Ok(began.elapsed().as_secs_f64())
            }));
        }
        planned.push((name, identity, input, known, action, reason));
    }
    let mut elapsed = run_at_most(jobs, work);
    let mut outcomes = Vec::with_capacity(planned.len());
    let mut failure = None;
    for (index, (name, identity, input, known, action, reason)) in planned.into_iter().enumerate() {
        let earlier = known.as_ref().and_then(|k| k.wall_s);
        let wall_s = match (action, elapsed.remove(&index)) {
            (Action::Reused, _) => earlier,
            (Action::Adopted, _) => None,
            (_, Some(Ok(seconds))) if action == Action::Continued => {
                Some(earlier.unwrap_or(0.0) + seconds)
            }
            (_, Some(Ok(seconds))) => Some(seconds),
            (_, Some(Err(error))) => {
                failure.get_or_insert(error);
                continue;
            }
            // Not started after an earlier failure.
            (_, None) => continue,
        };
        let fingerprint = hash_files(&identity)?;
        records.stages.insert(
            name,
            StageRecord {
                input,
                output: fingerprint.clone(),
                wall_s,
                last: action,
            },
        );
        records.save()?;
        outcomes.push(Outcome {
            fingerprint,
            action,
            reason,
        });
    }
    match failure {
        Some(error) => Err(error),
        None => Ok(outcomes),
    }
}

/// Runs `work` on at most `jobs` threads (on this one when `jobs` is 1), each item's result
/// under its index; once one fails, no further item starts.
fn run_at_most<F>(
    jobs: usize,
    work: Vec<(usize, F)>,
) -> BTreeMap<usize, Result<f64, ExperimentError>>
where
    F: FnOnce() -> Result<f64, ExperimentError> + Send,
{
    let queue = std::sync::Mutex::new(work.into_iter());
    let results = std::sync::Mutex::new(BTreeMap::new());
    let failed = std::sync::atomic::AtomicBool::new(false);
    let worker = || loop {
        if failed.load(std::sync::atomic::Ordering::SeqCst) {
            return;
        }
        let Some((index, item)) = queue.lock().expect("no worker panics holding it").next() else {
            return;
        };
        let result = item();
        if result.is_err() {
            failed.store(true, std::sync::atomic::Ordering::SeqCst);
        }
        results
            .lock()
            .expect("no worker panics holding it")
            .insert(index, result);
    };
    if jobs <= 1 {
        worker();
    } else {
        std::thread::scope(|scope| {
            for _ in 0..jobs {
                scope.spawn(worker);
            }
        });
    }
    results.into_inner().expect("the workers have ended")
}

/// Whether `path` holds anything but a lock and unfinished temporary files: an output whose
/// removal could lose work.
fn holds_work(path: &Path) -> Result<bool, ExperimentError> {
    let io = |source| ExperimentError::Io {
        path: path.to_path_buf(),
        source,
    };
    if !path.is_dir() {
        return Ok(path.exists());
    }
    for entry in std::fs::read_dir(path).map_err(io)? {
        let name = entry.map_err(io)?.file_name();
        let name = name.to_string_lossy();
        if name != vapo_io::lock::LOCK_FILE && !vapo_io::io::is_temporary(&name) {
            return Ok(true);
        }
    }
    Ok(false)
}

fn is_link(path: &Path) -> bool {
    std::fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_symlink())
}

/// Removes a stage's earlier output ([`run_stages`] has refused one reached through a
/// symbolic link, data placed in the experiment by hand).
fn remove_output(path: &Path) -> Result<(), ExperimentError> {
    let Ok(meta) = std::fs::symlink_metadata(path) else {
        return Ok(());
    };
    let removed = if meta.is_dir() {
        std::fs::remove_dir_all(path)
    } else {
        std::fs::remove_file(path)
    };
    removed.map_err(|source| ExperimentError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// SHA-256 of each file's name and bytes, in order; a missing file counts as empty.
pub fn hash_files(paths: &[PathBuf]) -> Result<String, ExperimentError> {
    let mut hasher = Sha256::new();
    for path in paths {
        let bytes = match std::fs::read(path) {
            Ok(bytes) => bytes,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
            Err(source) => {
                return Err(ExperimentError::Io {
                    path: path.clone(),
                    source,
                })
            }
        };
        let name = path.file_name().unwrap_or_default().to_string_lossy();
        hasher.update((name.len() as u64).to_le_bytes());
        hasher.update(name.as_bytes());
        hasher.update((bytes.len() as u64).to_le_bytes());
        hasher.update(&bytes);
    }
    Ok(hex(&hasher.finalize()))
}

fn hash_strings(parts: &[String]) -> String {
    let mut hasher = Sha256::new();
    for part in parts {
        hasher.update((part.len() as u64).to_le_bytes());
        hasher.update(part.as_bytes());
    }
    hex(&hasher.finalize())
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Whether `recorded` (a setting read back from a stage's record) is `expected`, compared
/// after the same JSON round trip.
pub fn same_settings<T: Serialize + DeserializeOwned + PartialEq>(
    recorded: &T,
    expected: &T,
) -> bool {
    let round_trip = serde_json::to_vec(expected)
        .ok()
        .and_then(|bytes| serde_json::from_slice::<T>(&bytes).ok());
    round_trip.as_ref() == Some(recorded)
}

/// Whether two recorded paths name the same place: equal as written, or resolving (links
/// followed, relative to the current directory as every command reads them) to the same
/// existing file. An output made by a single command records its inputs as that command was
/// given them, so an experiment adopting it through a link sees another spelling.
pub fn same_path(a: &Path, b: &Path) -> bool {
    a == b
        || matches!(
            (std::fs::canonicalize(a), std::fs::canonicalize(b)),
            (Ok(x), Ok(y)) if x == y
        )
}

pub fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T, ExperimentError> {
    let bytes = std::fs::read(path).map_err(|source| ExperimentError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_slice(&bytes).map_err(|e| ExperimentError::Record {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}

pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), ExperimentError> {
    let bytes = serde_json::to_vec_pretty(value).expect("experiment records serialise");
    write_file(path, &bytes)
}

pub fn write_file(path: &Path, bytes: &[u8]) -> Result<(), ExperimentError> {
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|source| ExperimentError::Io {
            path: parent.to_path_buf(),
            source,
        })?;
    }
    vapo_io::io::write_atomic(path, bytes).map_err(|source| ExperimentError::Io {
        path: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Mutex;

    fn run_stage(
        records: &mut Records,
        stage: Stage,
        started: &(dyn Fn(&str, Action, Option<&str>) + Sync),
    ) -> Result<Outcome, ExperimentError> {
        let mut outcomes = run_stages(records, vec![stage], 1, &Reruns::default(), started)?;
        Ok(outcomes.pop().expect("one stage, one outcome"))
    }

    fn stage<'a>(
        dir: &Path,
        input: &'a str,
        found: Found,
        ran: &'a Mutex<Option<bool>>,
    ) -> Stage<'a> {
        let output = dir.join("out.txt");
        let written = output.clone();
        Stage {
            name: "s".into(),
            output: output.clone(),
            inputs: vec![input.into()],
            check: Box::new(move || Ok(found)),
            run: Box::new(move |continued| {
                *ran.lock().unwrap() = Some(continued);
                std::fs::write(&written, input).unwrap();
                Ok(())
            }),
            identity: vec![output],
        }
    }

    #[test]
    fn an_output_the_records_do_not_know_is_adopted_without_a_wall_time() {
        let dir = tempfile::tempdir().unwrap();
        let mut records = Records::open(dir.path()).unwrap();
        let ran = Mutex::new(None);
        let quiet = |_: &str, _: Action, _: Option<&str>| {};
        std::fs::write(dir.path().join("out.txt"), "made by hand").unwrap();
        let adopted = run_stage(
            &mut records,
            stage(dir.path(), "a", Found::Complete, &ran),
            &quiet,
        )
        .unwrap();
        assert_eq!(
            (adopted.action, ran.lock().unwrap().take()),
            (Action::Adopted, None)
        );
        assert_eq!(records.stages["s"].wall_s, None);
        let again = run_stage(
            &mut records,
            stage(dir.path(), "a", Found::Complete, &ran),
            &quiet,
        )
        .unwrap();
        assert_eq!(
            (again.action, ran.lock().unwrap().take()),
            (Action::Reused, None)
        );
        assert_eq!(Records::open(dir.path()).unwrap().stages["s"].wall_s, None);
    }

    #[test]
    fn an_out_of_date_output_that_took_over_a_minute_is_kept_until_a_rerun_allows_it() {
        let dir = tempfile::tempdir().unwrap();
        let mut records = Records::open(dir.path()).unwrap();
        let ran = Mutex::new(None);
        let quiet = |_: &str, _: Action, _: Option<&str>| {};
        run_stage(
            &mut records,
            stage(dir.path(), "a", Found::Missing, &ran),
            &quiet,
        )
        .unwrap();
        records.stages.get_mut("s").unwrap().wall_s = Some(KEPT_AFTER_S + 1.0);
        ran.lock().unwrap().take();
        let different = || Found::Different("made with other settings".into());
        let error = run_stages(
            &mut records,
            vec![stage(dir.path(), "a", different(), &ran)],
            1,
            &Reruns::default(),
            &quiet,
        )
        .err()
        .expect("refused");
        let message = error.to_string();
        assert!(
            message.contains("s (made with other settings; made in 1 min)")
                && message.contains("--rerun s"),
            "{message}"
        );
        assert_eq!(*ran.lock().unwrap(), None);
        assert_eq!(
            std::fs::read_to_string(dir.path().join("out.txt")).unwrap(),
            "a"
        );
        // Allowed by name, by a prefix of it, or by --force.
        assert!(Reruns {
            stages: vec!["s".into()],
            all: false
        }
        .allows("s"));
        assert!(Reruns {
            stages: vec!["lift".into()],
            all: false
        }
        .allows("lift/vapo-seed0"));
        assert!(!Reruns {
            stages: vec!["lift".into()],
            all: false
        }
        .allows("lift-seen/x"));
        let rerun = run_stages(
            &mut records,
            vec![stage(dir.path(), "b", different(), &ran)],
            1,
            &Reruns {
                stages: vec!["s".into()],
                all: false,
            },
            &quiet,
        )
        .unwrap();
        assert_eq!(rerun[0].action, Action::Reran);
        assert_eq!(
            std::fs::read_to_string(dir.path().join("out.txt")).unwrap(),
            "b"
        );
    }

    #[test]
    fn an_output_of_unknown_making_time_is_never_removed_unasked() {
        let dir = tempfile::tempdir().unwrap();
        let mut records = Records::open(dir.path()).unwrap();
        let ran = Mutex::new(None);
        let quiet = |_: &str, _: Action, _: Option<&str>| {};
        std::fs::write(dir.path().join("out.txt"), "made by hand").unwrap();
        let found = Found::Different("other settings".into());
        let error = run_stage(&mut records, stage(dir.path(), "a", found, &ran), &quiet)
            .err()
            .expect("refused");
        assert!(matches!(error, ExperimentError::WouldRerun(_)), "{error}");
        assert_eq!(
            std::fs::read_to_string(dir.path().join("out.txt")).unwrap(),
            "made by hand"
        );
    }

    #[cfg(unix)]
    #[test]
    fn a_linked_directory_is_the_same_path_and_another_directory_is_not() {
        let dir = tempfile::tempdir().unwrap();
        let (real, other, link) = (
            dir.path().join("labels-c"),
            dir.path().join("labels-d"),
            dir.path().join("labels"),
        );
        std::fs::create_dir(&real).unwrap();
        std::fs::create_dir(&other).unwrap();
        std::os::unix::fs::symlink(&real, &link).unwrap();
        assert!(same_path(&link, &real));
        assert!(!same_path(&link, &other));
        assert!(same_path(Path::new("gone/x"), Path::new("gone/x")));
        assert!(!same_path(Path::new("gone/x"), Path::new("gone/y")));
    }

    #[test]
    fn a_stage_reruns_when_its_inputs_change_even_if_its_own_settings_match() {
        let dir = tempfile::tempdir().unwrap();
        let mut records = Records::open(dir.path()).unwrap();
        let ran = Mutex::new(None);
        let quiet = |_: &str, _: Action, _: Option<&str>| {};
        let first = run_stage(
            &mut records,
            stage(dir.path(), "a", Found::Missing, &ran),
            &quiet,
        )
        .unwrap();
        assert_eq!(
            (first.action, ran.lock().unwrap().take()),
            (Action::Ran, Some(false))
        );

        let again = run_stage(
            &mut records,
            stage(dir.path(), "a", Found::Complete, &ran),
            &quiet,
        )
        .unwrap();
        assert_eq!(
            (again.action, ran.lock().unwrap().take()),
            (Action::Reused, None)
        );
        assert_eq!(again.fingerprint, first.fingerprint);

        let short = run_stage(
            &mut records,
            stage(dir.path(), "a", Found::Short, &ran),
            &quiet,
        )
        .unwrap();
        assert_eq!(
            (short.action, ran.lock().unwrap().take()),
            (Action::Continued, Some(true))
        );

        let changed = run_stage(
            &mut records,
            stage(dir.path(), "b", Found::Complete, &ran),
            &quiet,
        )
        .unwrap();
        assert_eq!(
            (changed.action, ran.lock().unwrap().take()),
            (Action::Reran, Some(false))
        );
        assert_ne!(changed.fingerprint, first.fingerprint);

        // The records survive a reopen.
        let reopened = Records::open(dir.path()).unwrap();
        assert_eq!(reopened.stages["s"].last, Action::Reran);
    }

    /// A stage named `name` writing its name to `DIR/name.txt`, running `work` first.
    fn named<'a>(
        dir: &Path,
        name: &str,
        work: impl FnOnce() -> Result<(), ExperimentError> + Send + 'a,
    ) -> Stage<'a> {
        let output = dir.join(format!("{name}.txt"));
        let (written, text) = (output.clone(), name.to_string());
        Stage {
            name: name.into(),
            output: output.clone(),
            inputs: vec![],
            check: Box::new(|| Ok(Found::Missing)),
            run: Box::new(move |_| {
                work()?;
                std::fs::write(&written, text).unwrap();
                Ok(())
            }),
            identity: vec![output],
        }
    }

    #[test]
    fn stages_given_two_jobs_run_at_the_same_time_and_are_recorded_in_order() {
        let dir = tempfile::tempdir().unwrap();
        let mut records = Records::open(dir.path()).unwrap();
        let (to_b, from_a) = std::sync::mpsc::channel();
        let (to_a, from_b) = std::sync::mpsc::channel();
        // Each waits for the other to have started: one at a time, both would time out.
        let meet = |to: std::sync::mpsc::Sender<()>, from: std::sync::mpsc::Receiver<()>| {
            move || {
                to.send(()).unwrap();
                from.recv_timeout(std::time::Duration::from_secs(30))
                    .map_err(|_| ExperimentError::Record {
                        path: PathBuf::new(),
                        reason: "the other stage did not start meanwhile".into(),
                    })
            }
        };
        let stages = vec![
            named(dir.path(), "a", meet(to_b, from_b)),
            named(dir.path(), "b", meet(to_a, from_a)),
        ];
        let order = Mutex::new(Vec::new());
        let outcomes = run_stages(
            &mut records,
            stages,
            2,
            &Reruns::default(),
            &|name, action, _| order.lock().unwrap().push((name.to_string(), action)),
        )
        .unwrap();
        let mut order = order.into_inner().unwrap();
        order.sort_by(|a, b| a.0.cmp(&b.0));
        assert_eq!(
            order,
            [
                ("a".to_string(), Action::Ran),
                ("b".to_string(), Action::Ran)
            ]
        );
        assert_eq!(outcomes.len(), 2);
        assert_eq!(
            outcomes[0].fingerprint,
            hash_files(&[dir.path().join("a.txt")]).unwrap()
        );
        assert_eq!(
            outcomes[1].fingerprint,
            hash_files(&[dir.path().join("b.txt")]).unwrap()
        );
        let reopened = Records::open(dir.path()).unwrap();
        assert!(reopened.stages["a"].wall_s.is_some() && reopened.stages["b"].wall_s.is_some());
    }

    #[test]
    fn after_a_failed_stage_none_starts_and_those_that_finished_are_kept() {
        let dir = tempfile::tempdir().unwrap();
        let mut records = Records::open(dir.path()).unwrap();
        let stages = vec![
            named(dir.path(), "first", || Ok(())),
            named(dir.path(), "broken", || {
                Err(ExperimentError::Record {
                    path: PathBuf::from("broken"),
                    reason: "fails on purpose".into(),
                })
            }),
            named(dir.path(), "last", || Ok(())),
        ];
        let told = Mutex::new(Vec::new());
        let error = run_stages(
            &mut records,
            stages,
            1,
            &Reruns::default(),
            &|name, _, _| told.lock().unwrap().push(name.to_string()),
        )
        .err()
        .expect("the broken stage fails");
        // A stage that never began is never announced.
        assert_eq!(told.into_inner().unwrap(), ["first", "broken"]);
        assert!(error.to_string().contains("fails on purpose"), "{error}");
        assert!(dir.path().join("first.txt").is_file());
        assert!(!dir.path().join("last.txt").exists());
        let reopened = Records::open(dir.path()).unwrap();
        let recorded: Vec<&str> = reopened.stages.keys().map(String::as_str).collect();
        assert_eq!(recorded, ["first"]);
    }
}
