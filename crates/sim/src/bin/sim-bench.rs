//! `sim-bench`: times batched physics steps of a model, for the side-by-side benchmark script
//! (bench/step_peers.py), which times MuJoCo in the same run. The batch (`sim::Batch`) steps
//! its envs in the server's path: the env loop (`sim::batch::EnvLoop`, one workspace per
//! thread) and per-env physics (`sim::batch::step_substeps`) that a session's Step runs, less
//! the server's reward, observation and features.
//!
//! `sim-bench MODEL.xml --envs N --threads T --steps S [--mode torque|pd] [--seed K]
//!  [--iterations N] [--tolerance X] [--stall-sweeps N] [--relaxation W]
//!  [--relaxation-after N] [--momentum true|false] [--substeps K] [--random-targets]
//!  [--compare-own-data]`
//!  (iterations, tolerance, stall sweeps, relaxation and momentum override the solver
//!  settings; the batch is stepped K physics steps per call with the controls held, as the
//!  server does per control step, default 1; --random-targets draws new controls in range
//!  every 4 steps; --compare-own-data also steps a copy of the envs each in a `Data` of its own,
//!  as the batch did before it kept one `State` per env, alternating batch calls with the
//!  batch so that both see the same machine load, checks that both end bit-identical, and
//!  adds "own_data_seconds" and "own_data_steps_per_second")
//! Every env starts at `qpos0` with small random joint velocities (seeded) and zero controls,
//! so a humanoid falls and lies on the ground; `dt` = 1/120 s, contacts on. Prints one JSON
//! line: {"envs", "threads", "steps", "seconds", "steps_per_second", "mean_contacts",
//! "bad_states", "mean_solver_sweeps", "mean_newton_iterations", "capped_solves",
//! "warm_started"} (contacts, sweeps, servo Newton iterations, and the fractions of solves
//! stopped at the sweep cap and started from the previous impulses: means over every env of
//! the last physics step of each batch call). Errors → exit 2 with a one-line message.

use rayon::prelude::*;
use sim::{Batch, Constraints, ControlMode, Data};
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Instant;

struct Args {
    model: String,
    envs: usize,
    threads: usize,
    steps: usize,
    mode: ControlMode,
    seed: u64,
    iterations: Option<usize>,
    tolerance: Option<f64>,
    relaxation: Option<f64>,
    relaxation_after: Option<usize>,
    momentum: Option<bool>,
    stall_sweeps: Option<usize>,
    substeps: usize,
    random_targets: bool,
    compare_own_data: bool,
}

fn parse(args: &[String]) -> Result<Args, String> {
    let mut out = Args {
        model: String::new(),
        envs: 1,
        threads: 1,
        steps: 480,
        mode: ControlMode::Torque,
        seed: 0,
        iterations: None,
        tolerance: None,
        relaxation: None,
        relaxation_after: None,
        momentum: None,
        stall_sweeps: None,
        substeps: 1,
        random_targets: false,
        compare_own_data: false,
    };
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let flag = a.as_str();
        // The flag's value, or a message saying what it needs.
        let mut value = |kind: &str| -> Result<String, String> {
            it.next()
                .cloned()
                .ok_or_else(|| format!("{flag} needs {kind}"))
        };
        match flag {
            "--envs" => out.envs = parse_as(flag, value("a count")?)?,
            "--threads" => out.threads = parse_as(flag, value("a count")?)?,
            "--steps" => out.steps = parse_as(flag, value("a count")?)?,
            "--iterations" => out.iterations = Some(parse_as(flag, value("a count")?)?),
            "--tolerance" => out.tolerance = Some(parse_as(flag, value("a number")?)?),
            "--relaxation" => out.relaxation = Some(parse_as(flag, value("a number")?)?),
            "--relaxation-after" => out.relaxation_after = Some(parse_as(flag, value("a count")?)?),
            "--momentum" => out.momentum = Some(parse_as(flag, value("true or false")?)?),
            "--stall-sweeps" => out.stall_sweeps = Some(parse_as(flag, value("a count")?)?),
            "--substeps" => out.substeps = parse_as(flag, value("a count")?)?,
            "--random-targets" => out.random_targets = true,
            "--compare-own-data" => out.compare_own_data = true,
            "--seed" => out.seed = parse_as(flag, value("a number")?)?,
            "--mode" => {
                out.mode = match value("torque or pd")?.as_str() {
                    "torque" => ControlMode::Torque,
                    "pd" => ControlMode::Native,
                    m => return Err(format!("--mode must be torque or pd, got {m}")),
                }
            }
            s if s.starts_with("--") => return Err(format!("unknown flag {s}")),
            s => out.model = s.to_string(),
        }
    }
    if out.model.is_empty() {
        return Err(
            "usage: sim-bench MODEL.xml --envs N --threads T --steps S [--mode torque|pd]".into(),
        );
    }
    if out.envs == 0 || out.threads == 0 {
        return Err("--envs and --threads must be at least 1".into());
    }
    if out.substeps == 0 || !out.steps.is_multiple_of(out.substeps) {
        return Err("--substeps must be at least 1 and divide --steps".into());
    }
    if out.random_targets && 4 % out.substeps != 0 {
        return Err(
            "--random-targets draws targets every 4 steps: --substeps must divide 4".into(),
        );
    }
    Ok(out)
}

/// `value` parsed as T, or a message naming `flag`.
fn parse_as<T: std::str::FromStr>(flag: &str, value: String) -> Result<T, String>
where
    T::Err: std::fmt::Display,
{
    value
        .parse()
        .map_err(|e| format!("{flag}: {e} (got {value:?})"))
}

/// A small deterministic generator (SplitMix64) for the initial velocities.
fn splitmix(state: &mut u64) -> f64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
}

fn run(args: Args) -> Result<String, String> {
    let mut model = sim::mjcf::load_file(&args.model).map_err(|e| e.to_string())?;
    model.opt.timestep = 1.0 / 120.0;
    if let Some(n) = args.iterations {
        model.opt.solver.iterations = n;
    }
    if let Some(t) = args.tolerance {
        model.opt.solver.tolerance = t;
    }
    if let Some(w) = args.relaxation {
        model.opt.solver.relaxation = w;
    }
    if let Some(n) = args.relaxation_after {
        model.opt.solver.relaxation_after = n;
    }
    if let Some(n) = args.stall_sweeps {
        model.opt.solver.stall_sweeps = n;
    }
    if let Some(on) = args.momentum {
        model.opt.solver.momentum = on;
    }
    let model = Arc::new(model);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads)
        .build()
        .map_err(|e| e.to_string())?;
    let mut batch = Batch::new(model.clone(), args.envs);
    let mut rng = args.seed.wrapping_add(1);
    for d in &mut batch.envs {
        for v in d.qd.iter_mut() {
            *v = 0.6 * (splitmix(&mut rng) - 0.5);
        }
    }
    // Controls: zero, or with --random-targets new uniform targets within the control ranges
    // every 4 steps (30 Hz over 120 Hz physics), as a learner's random actions.
    let mut own: Vec<Data> = Vec::new();
    if args.compare_own_data {
        own = batch
            .envs
            .iter()
            .map(|state| {
                let mut d = Data::new(&model);
                d.load_state(state);
                d
            })
            .collect();
    }
    let mut own_seconds = 0.0;
    let mut ctrl = vec![0.0; args.envs * model.nu()];
    let mut contacts = 0usize;
    let mut iterations = 0usize;
    let mut newton = 0usize;
    let mut capped = 0usize;
    let mut warm = 0usize;
    let cap = model.opt.solver.iterations;
    let nu = model.nu().max(1);
    let mut seconds = 0.0;
    pool.install(|| {
        for s in (0..args.steps).step_by(args.substeps) {
            if args.random_targets && s % 4 == 0 {
                for (k, c) in ctrl.iter_mut().enumerate() {
                    let [lo, hi] = model.actuators[k % model.nu()]
                        .ctrl_range
                        .unwrap_or([-1.0, 1.0]);
                    *c = lo + (hi - lo) * splitmix(&mut rng);
                }
            }
            let start = Instant::now();
            batch.step(&ctrl, args.mode, args.substeps);
            seconds += start.elapsed().as_secs_f64();
            if args.compare_own_data {
                let start = Instant::now();
                own.par_iter_mut()
                    .zip(ctrl.par_chunks(nu))
                    .with_max_len(1)
                    .for_each(|(d, c)| {
                        for _ in 0..args.substeps {
                            sim::step::step(&model, d, c, args.mode, Constraints::Solved);
                        }
                    });
                own_seconds += start.elapsed().as_secs_f64();
            }
            for d in &batch.envs {
                newton += d.servo_newton_iterations;
                contacts += d.contacts.len();
                iterations += d.solver_sweeps;
                capped += usize::from(d.solver_sweeps >= cap);
                warm += usize::from(d.warm_started);
            }
        }
    });
    let total = (args.steps * args.envs) as f64;
    let mut own_fields = String::new();
    if args.compare_own_data {
        let same = own
            .iter()
            .zip(&batch.envs)
            .all(|(d, s)| d.q == s.q && d.qd == s.qd && d.time == s.time);
        if !same {
            return Err("the envs stepped in their own Data ended elsewhere than the batch".into());
        }
        own_fields = format!(
            ", \"own_data_seconds\": {own_seconds}, \"own_data_steps_per_second\": {}",
            total / own_seconds
        );
    }
    let samples = ((args.steps / args.substeps) * args.envs).max(1) as f64;
    let bad: u64 = batch.envs.iter().map(|d| d.bad_state_count).sum();
    Ok(format!(
        "{{\"envs\": {}, \"threads\": {}, \"steps\": {}, \"seconds\": {seconds}, \"steps_per_second\": {}, \"mean_contacts\": {}, \"bad_states\": {bad}, \"mean_solver_sweeps\": {}, \"mean_newton_iterations\": {}, \"capped_solves\": {}, \"warm_started\": {}{own_fields}}}",
        args.envs,
        args.threads,
        args.steps,
        total / seconds,
        contacts as f64 / samples,
        iterations as f64 / samples,
        newton as f64 / samples,
        capped as f64 / samples,
        warm as f64 / samples
    ))
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match parse(&args).and_then(run) {
        Ok(line) => {
            println!("{line}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("sim-bench: {e}");
            ExitCode::from(2)
        }
    }
}
