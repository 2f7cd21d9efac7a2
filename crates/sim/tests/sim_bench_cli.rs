//! `sim-bench` on bad arguments: exit code 2 and one line on stderr that names the problem;
//! a good call on the same model first, so a failure here is about argument handling.

use std::process::Command;

const MODEL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/amp_humanoid.xml");

fn sim_bench(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_sim-bench"))
        .args(args)
        .output()
        .expect("sim-bench runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).trim().to_string(),
    )
}

#[test]
fn good_arguments_print_one_json_line() {
    let (code, out, err) = sim_bench(&[MODEL, "--envs", "2", "--steps", "8", "--substeps", "4"]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.trim().starts_with('{') && out.contains("\"steps_per_second\""),
        "{out}"
    );
}

#[test]
fn bad_arguments_are_rejected_with_a_message() {
    let cases: &[(&[&str], &str)] = &[
        (&[MODEL, "--envs", "x"], "--envs"),
        (&[MODEL, "--envs"], "--envs needs"),
        (&[MODEL, "--relaxation", "fast"], "--relaxation"),
        (&[MODEL, "--momentum", "yes"], "--momentum"),
        (&[MODEL, "--stall-sweeps", "-1"], "--stall-sweeps"),
        (&[MODEL, "--steps", "8", "--substeps", "3"], "--substeps"),
        (
            &[
                MODEL,
                "--steps",
                "12",
                "--substeps",
                "3",
                "--random-targets",
            ],
            "--substeps",
        ),
        (&[MODEL, "--substeps", "0"], "--substeps"),
        (&[MODEL, "--mode", "velocity"], "--mode"),
        (&[MODEL, "--threads", "0"], "--threads"),
        (&[MODEL, "--warp"], "unknown flag --warp"),
        (&["--envs", "2"], "usage"),
        (&["/no/such/model.xml"], "model.xml"),
    ];
    for (args, says) in cases {
        let (code, _, err) = sim_bench(args);
        assert_eq!(code, 2, "{args:?}: exit {code}, stderr {err:?}");
        assert!(
            err.contains(says),
            "{args:?}: stderr {err:?} does not say {says:?}"
        );
        assert_eq!(err.lines().count(), 1, "{args:?}: {err:?}");
    }
}
