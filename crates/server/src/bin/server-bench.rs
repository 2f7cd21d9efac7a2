//! `server-bench`: in-process batch stepping of the rollout env, with no gRPC in between, for
//! the overhead figure of `bench/server_throughput.py` (overhead = 1 − gRPC / in-process).
//!
//! `server-bench --envs 64,256,1024,4096 --seconds 5 --threads 2`
//! prints one JSON object per env count: {"envs", "steps", "wall_s", "env_steps_per_s",
//! "sim_s_per_s"}. Each measurement builds the same response tensors the service sends (the
//! session's Step), with uniform random actions in [−1, 1], after a warm-up of 3 steps.

use clap::Parser;
use rand::{Rng, SeedableRng};
use server::pb::SessionConfig;
use server::session::Session;
use std::sync::Arc;
use std::time::Instant;

#[derive(Parser)]
struct Cli {
    /// Env counts, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "64,256,1024,4096")]
    envs: Vec<u32>,
    /// Wall-clock seconds per env count (at least 3 steps are timed).
    #[arg(long, default_value_t = 5.0)]
    seconds: f64,
    /// Physics threads.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Episode length (control steps).
    #[arg(long, default_value_t = 300)]
    episode_length: u32,
    /// Also time bare physics (sim::Batch, 4 substeps, PD targets at the joint-range middle).
    #[arg(long)]
    physics_only: bool,
}

fn main() -> Result<(), String> {
    let cli = Cli::parse();
    let cfg = server::ServerConfig {
        threads: cli.threads,
        ..Default::default()
    };
    let state = server::build_state(&cfg)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    for &n in &cli.envs {
        let config = SessionConfig {
            num_envs: n,
            seed: 1,
            episode_length: cli.episode_length,
            enable_termination: true,
            ..Default::default()
        };
        let (env_cfg, filled) =
            server::config::resolve(&config, &state.model, state.default_dataset(), u32::MAX)
                .map_err(|e| e.message)?;
        let control_dt = env_cfg.control_dt;
        let shared = Arc::new(server::env::EnvShared::new(
            state.model.clone(),
            state.default_dataset().clone(),
            env_cfg,
        )?);
        let spec = server::session::build_spec("bench", &shared, filled, 0);
        let nu = shared.actions.dim();
        let pool = state.pool.clone();
        let mut session = pool.install(|| Session::new("bench".into(), shared, spec));
        pool.install(|| session.reset(&[], false))
            .map_err(|e| e.message)?;
        let mut actions = vec![0.0; n as usize * nu];
        let mut step = |session: &mut Session, actions: &mut Vec<f64>| -> Result<(), String> {
            for a in actions.iter_mut() {
                *a = rng.random_range(-1.0..1.0);
            }
            pool.install(|| session.step(actions, false))
                .map(|_| ())
                .map_err(|e| e.message)
        };
        for _ in 0..3 {
            step(&mut session, &mut actions)?;
        }
        let start = Instant::now();
        let mut steps = 0u64;
        while steps < 3 || start.elapsed().as_secs_f64() < cli.seconds {
            step(&mut session, &mut actions)?;
            steps += 1;
        }
        let wall = start.elapsed().as_secs_f64();
        let env_steps = steps as f64 * n as f64 / wall;
        if cli.physics_only {
            let mut batch = sim::Batch::new(state.model.clone(), n as usize);
            let mid = server::actions::ActionMap::new(&state.model).mid;
            let ctrl: Vec<f64> = (0..n as usize).flat_map(|_| mid.iter().copied()).collect();
            let t = Instant::now();
            let mut k = 0;
            while k < 3 || t.elapsed().as_secs_f64() < cli.seconds {
                pool.install(|| batch.step(&ctrl, sim::ControlMode::Native, 4));
                k += 1;
            }
            let rate = k as f64 * n as f64 / t.elapsed().as_secs_f64();
            eprintln!("physics only: {n} envs, {rate:.1} env steps/s");
        }
        println!(
            "{{\"envs\": {n}, \"steps\": {steps}, \"wall_s\": {wall:.4}, \"env_steps_per_s\": {env_steps:.1}, \"sim_s_per_s\": {:.2}}}",
            env_steps * control_dt
        );
    }
    Ok(())
}
