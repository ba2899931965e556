//! `sperseus.solve`: the CLI's `solve` on a model, with its options as keyword
//! arguments, on a worker thread with the GIL released.
//!
//! The keyword arguments are parsed by the CLI's own parser (`time_limit=5`
//! is `--time-limit=5`), mapped to the solver's options by the CLI's own
//! methods (`SolveArgs::mdp_options`, `perseus_options`, `limits`), and the
//! policy file and report are made as `sperseus solve` makes them, so a
//! Python solve equals the CLI's on the same model and options. The solve
//! runs on a copy of the model's diagrams.
//!
//! Ctrl-C (`KeyboardInterrupt`) while the solve runs sets its stop flag: the
//! solver stops at its next check and the best policy so far is returned,
//! its `stop_reason` `"interrupted"`.

use std::path::PathBuf;
use std::time::Instant;

use clap::{CommandFactory, Parser};
use pyo3::exceptions::{PyKeyboardInterrupt, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict};

use sperseus::cli::solve::SolveArgs;
use sperseus::cli::{Cli, Command};
use sperseus::policy::{CheckpointWriter, PolicyError as LibPolicyError, PolicyFile};
use sperseus::solve::mdp;
use sperseus::solve::perseus;
use sperseus::solve::{ProgressEvent, Report, SeriesPoint, SolveError as LibSolveError, StopFlag};
use sperseus::Model;

use crate::errors::{internal_error, policy_error, SolveError};
use crate::model::PyModel;
use crate::policy::PyPolicy;
use crate::worker::{self, Reporter};

/// CLI options of `solve` that are not keyword arguments: where and how the
/// CLI writes its results (a `Policy` has `save`, which picks the encoding by
/// the file's extension, and `report`), its display, and `resume`, which takes
/// a `Policy` too.
const NOT_KEYWORDS: [&str; 5] = ["output", "format", "report", "quiet", "resume"];

/// One keyword argument: a long option of `sperseus solve`.
struct Keyword {
    /// The keyword (`time_limit`).
    name: String,
    /// The CLI's option (`time-limit`).
    long: String,
    /// Whether the option is a flag (a `bool` keyword).
    flag: bool,
    /// Whether the option takes `true` or `false` (a `bool` keyword too,
    /// passed as its value).
    boolean: bool,
    /// Its help text.
    help: String,
}

/// The keyword arguments of `solve`, read from the CLI's parser (so an option
/// added to the CLI is a keyword argument too).
fn keywords() -> Vec<Keyword> {
    let cli = Cli::command();
    let Some(solve) = cli.find_subcommand("solve") else {
        return Vec::new();
    };
    solve
        .get_arguments()
        .filter_map(|a| {
            let long = a.get_long()?;
            let name = long.replace('-', "_");
            if NOT_KEYWORDS.contains(&name.as_str()) || name == "help" {
                return None;
            }
            Some(Keyword {
                name,
                long: long.to_string(),
                flag: !a.get_action().takes_values(),
                boolean: {
                    let mut values: Vec<String> = a
                        .get_possible_values()
                        .iter()
                        .map(|v| v.get_name().to_string())
                        .collect();
                    values.sort();
                    values == ["false", "true"]
                },
                help: a.get_help().map(|h| h.to_string()).unwrap_or_default(),
            })
        })
        .collect()
}

/// The keyword arguments `solve` takes besides `progress` and `checkpoint`:
/// a list of `(name, is_flag, help)`, from the CLI's `solve` options (each
/// `name` is the CLI's `--name` with `_` for `-`; `resume` takes a `Policy`
/// or a path).
#[pyfunction]
pub fn solve_options() -> Vec<(String, bool, String)> {
    let mut v: Vec<(String, bool, String)> = keywords()
        .into_iter()
        .map(|k| (k.name, k.flag, k.help))
        .collect();
    v.push((
        "resume".into(),
        false,
        "POMDPs: continue from the vectors of this policy (a Policy or a policy file)".into(),
    ));
    v
}

/// The CLI's `SolveArgs` for the keyword arguments, and the `resume` policy.
fn parse_options(
    model: &PyModel,
    options: Option<&Bound<'_, PyDict>>,
) -> PyResult<(SolveArgs, Option<PolicyFile>)> {
    let known = keywords();
    let mut argv: Vec<String> = vec![
        "sperseus".into(),
        "solve".into(),
        model.meta.file.clone(),
        "--output=python".into(),
        "--quiet".into(),
    ];
    let mut resume = None;
    if let Some(options) = options {
        for (k, v) in options.iter() {
            let name: String = k.extract()?;
            if v.is_none() {
                continue;
            }
            if name == "resume" {
                resume = Some(resume_policy(&v)?);
                continue;
            }
            let Some(kw) = known.iter().find(|kw| kw.name == name) else {
                return Err(PyTypeError::new_err(format!(
                    "solve() got an unexpected keyword argument '{name}'"
                )));
            };
            let is_bool = v.is_instance_of::<PyBool>();
            match (kw.flag, is_bool) {
                (true, true) => {
                    if v.extract::<bool>()? {
                        argv.push(format!("--{}", kw.long));
                    }
                }
                (true, false) => {
                    return Err(PyTypeError::new_err(format!(
                        "solve(): `{name}` is a flag: pass True or False"
                    )))
                }
                (false, true) if kw.boolean => {
                    argv.push(format!("--{}={}", kw.long, v.extract::<bool>()?));
                }
                (false, true) => {
                    return Err(PyTypeError::new_err(format!(
                        "solve(): `{name}` takes a value, not True or False"
                    )))
                }
                (false, false) => argv.push(format!("--{}={}", kw.long, v.str()?)),
            }
        }
    }
    match Cli::try_parse_from(&argv) {
        Ok(Cli {
            command: Command::Solve(args),
        }) => Ok((*args, resume)),
        Ok(_) => Err(internal_error(
            "the solve command line parsed as another command",
        )),
        Err(e) => {
            // clap's message, up to its usage lines, on one line.
            let text = e.to_string();
            let head = text.split("\n\n").next().unwrap_or_default();
            let head: Vec<&str> = head.split_whitespace().collect();
            let head = head.join(" ");
            let head = head.strip_prefix("error: ").unwrap_or(&head);
            Err(PyValueError::new_err(format!(
                "solve(): invalid options (as the CLI's flags): {head}"
            )))
        }
    }
}

/// The policy to resume from: a `Policy`, or the path of a policy file.
fn resume_policy(v: &Bound<'_, PyAny>) -> PyResult<PolicyFile> {
    if let Ok(p) = v.cast::<PyPolicy>() {
        return Ok(p.get().file.clone());
    }
    let path: PathBuf = v.extract().map_err(|_| {
        PyTypeError::new_err("solve(): `resume` takes a Policy or the path of a policy file")
    })?;
    let py = v.py();
    py.detach(|| crate::guarded(|| PolicyFile::read(&path)))?
        .map_err(|e| policy_error(&e))
}

/// Why a solve failed.
enum Failure {
    /// The solver refused the options (a `ValueError`).
    Options(String),
    /// The solver failed (diagram limits, memory).
    Solve(String),
    /// Making or writing the policy file failed.
    Policy(LibPolicyError),
    /// Writing a checkpoint failed.
    Checkpoint(String),
}

impl From<LibSolveError> for Failure {
    fn from(e: LibSolveError) -> Self {
        match e {
            LibSolveError::Options(m) => Failure::Options(m),
            e => Failure::Solve(e.to_string()),
        }
    }
}

impl From<LibPolicyError> for Failure {
    fn from(e: LibPolicyError) -> Self {
        Failure::Policy(e)
    }
}

impl Failure {
    fn into_py(self) -> PyErr {
        match self {
            Failure::Options(m) => PyValueError::new_err(m),
            Failure::Solve(m) => SolveError::new_err(m),
            Failure::Policy(e) => policy_error(&e),
            Failure::Checkpoint(m) => SolveError::new_err(format!("checkpoint: {m}")),
        }
    }
}

/// A progress report for the Python callback: iteration, value, seconds.
type Progress = (u64, f64, f64);

fn progress_of(e: &ProgressEvent) -> Progress {
    (e.iteration, e.value.unwrap_or(f64::NAN), e.elapsed)
}

/// The CLI's `solve` of an MDP, without its printing: the policy file and
/// the report. The final policy is written to `checkpoint` when given.
fn solve_mdp(
    mut model: Model,
    args: &SolveArgs,
    stop: StopFlag,
    checkpoint: Option<&PathBuf>,
    tx: Option<&Reporter<Progress>>,
) -> Result<(PolicyFile, Report), Failure> {
    model.mgr.set_node_limit(Some(args.max_nodes));
    let limits = args.limits(stop, false);
    let opts = args.mdp_options();
    let start = Instant::now();
    let mut series = Vec::new();
    let sol = mdp::solve(&mut model, &opts, &limits, &mut |e| {
        series.push(SeriesPoint::of(e));
        if let Some(tx) = tx {
            tx.send(progress_of(e));
        }
    })?;
    let seconds = start.elapsed().as_secs_f64();
    // The report may need a few new nodes even when the solve hit the limit.
    model.mgr.set_node_limit(None);
    let file = sol.to_policy(&model, args.mdp_options_list())?;
    if let Some(path) = checkpoint {
        file.write(path)?;
    }
    let report = sol
        .report(&mut model, seconds)
        .map_err(|e| Failure::Solve(e.to_string()))?;
    // The per-iteration series, as the CLI's report has it.
    Ok((file, Report { series, ..report }))
}

/// The CLI's `solve` of a POMDP, without its printing. With `checkpoint`, the
/// policy so far is written there after iterations, at most every 0.25 s (as the CLI writes
/// `-o`), and the final one at the end.
fn solve_pomdp(
    mut model: Model,
    args: &SolveArgs,
    resume: Option<PolicyFile>,
    stop: StopFlag,
    checkpoint: Option<&PathBuf>,
    tx: Option<&Reporter<Progress>>,
) -> Result<(PolicyFile, Report), Failure> {
    model.mgr.set_node_limit(Some(args.max_nodes));
    let limits = args.limits(stop, true);
    let mut opts = args.perseus_options();
    if let Some(p) = resume {
        p.check_model(&model)?;
        opts.resume = Some(p);
    }
    let start = Instant::now();
    let options = args.options_list();
    let writer = checkpoint.map(|p| CheckpointWriter::start(p.clone()));
    let mut build_error = None;
    let mut series = Vec::new();
    let result = perseus::solve(
        &mut model,
        &opts,
        &limits,
        &mut |e| {
            series.push(SeriesPoint::of(e));
            if let Some(tx) = tx {
                tx.send(progress_of(e));
            }
        },
        &mut |model, sol| {
            if let Some(w) = writer.as_ref().filter(|w| w.due()) {
                match sol.to_policy(model, options.clone()) {
                    Ok(f) => w.send(f),
                    Err(e) => build_error = Some(e.to_string()),
                }
            }
        },
    );
    // Every checkpoint is on disk (or failed) before the final one.
    let write_error = build_error.or(writer.and_then(CheckpointWriter::finish));
    if let Some(e) = write_error {
        return Err(Failure::Checkpoint(e));
    }
    let sol = result?;
    let seconds = start.elapsed().as_secs_f64();
    model.mgr.set_node_limit(None);
    let file = sol.to_policy(&model, args.options_list())?;
    if let Some(path) = checkpoint {
        file.write(path)?;
    }
    let report = sol
        .report(&mut model, seconds)
        .map_err(|e| Failure::Solve(e.to_string()))?;
    // The per-iteration series, as the CLI's report has it.
    Ok((file, Report { series, ..report }))
}

/// Solves a model as `sperseus solve` does and returns the policy.
///
/// The CLI's `solve` options are keyword arguments (`time_limit`,
/// `iterations`, `tolerance`, `discount`, `horizon`, `seed`, `rounds`,
/// `beliefs`, `max_vectors`, `episode_length`, `explore`, `trials`, `threads`,
/// `strategy_search`, `max_nodes`, `max_error`, `merge_inside`, `reachable`,
/// `backups`, `ignore_constraints`, `resume`; see `solve_options()`); `None`
/// means the default. `progress(iteration, value, seconds)` is called on the
/// calling thread after each iteration (`value`: `V(b0)` of the current
/// iterate, NaN when unknown); it may return `False` to stop the solve. With
/// `checkpoint`, the policy so far is written to that file after an
/// iteration at most every 0.25 s (POMDPs) and at the end.
///
/// Ctrl-C (`KeyboardInterrupt`), in the solve or in `progress`, stops the
/// solve cleanly and returns the best policy so far (`stop_reason`
/// `"interrupted"`). Another exception raised by `progress` stops the solve
/// and is raised.
#[pyfunction]
#[pyo3(signature = (model, *, progress = None, checkpoint = None, **options))]
pub fn solve(
    py: Python<'_>,
    model: &PyModel,
    progress: Option<Py<PyAny>>,
    checkpoint: Option<PathBuf>,
    options: Option<&Bound<'_, PyDict>>,
) -> PyResult<PyPolicy> {
    let (args, resume) = parse_options(model, options)?;
    let pomdp = !model.meta.obs_vars.is_empty();
    if pomdp {
        if let Some(flag) = args.mdp_only_flag() {
            let name = flag.trim_start_matches('-').replace('-', "_");
            return Err(PyValueError::new_err(format!(
                "solve(): `{name}` applies to MDPs only, and {} is a POMDP",
                model.meta.file
            )));
        }
    } else if resume.is_some() {
        return Err(PyValueError::new_err(
            "solve(): `resume` applies to POMDPs only",
        ));
    }
    if let Some(g) = args.discount {
        // (A discount outside (0, 1] is the solver's error, not a warning.)
        if g != model.meta.discount && g > 0.0 && g <= 1.0 {
            let text = format!(
                "solving with discount {g} instead of the file's {}",
                model.meta.discount
            );
            let text = std::ffi::CString::new(text).unwrap_or_default();
            PyErr::warn(
                py,
                &py.get_type::<pyo3::exceptions::PyUserWarning>(),
                &text,
                1,
            )?;
        }
    }
    let replica = py.detach(|| model.replica())?;
    let has_progress = progress.is_some();
    let stop = StopFlag::new();
    let work_stop = stop.clone();
    let checkpoint = checkpoint.as_ref();
    let args = &args;
    let waited = worker::run(
        py,
        &stop,
        move |reporter: &Reporter<Progress>| {
            // Without a callback the solver does not wait for Python.
            let tx = has_progress.then_some(reporter);
            if pomdp {
                solve_pomdp(replica, args, resume, work_stop, checkpoint, tx)
            } else {
                solve_mdp(replica, args, work_stop, checkpoint, tx)
            }
        },
        |py, (it, value, seconds): Progress| {
            let Some(f) = &progress else {
                return Ok(());
            };
            let r = f.bind(py).call1((it, value, seconds))?;
            if r.is_instance_of::<PyBool>() && !r.extract::<bool>()? {
                stop.stop();
            }
            Ok(())
        },
    )?;
    if let Some(e) = waited.error {
        if !e.is_instance_of::<PyKeyboardInterrupt>(py) {
            return Err(e);
        }
    }
    match waited.result {
        Ok((file, report)) => Ok(PyPolicy::new(file, Some(report))),
        Err(f) => Err(f.into_py()),
    }
}
