//! Small helpers shared by the JSON command-line tools (`sim-inspect`, `motion-inspect`):
//! errors are one-line strings, which the tools print on stderr before exiting with code 2.

use crate::model::Model;
use std::io::{Read, Write};
use std::process::ExitCode;

/// Loads an MJCF model, the error as one line.
pub fn load_model(path: &str) -> Result<Model, String> {
    crate::mjcf::load_file(path).map_err(|e| e.to_string())
}

/// All of standard input as text.
pub fn read_stdin() -> Result<String, String> {
    let mut text = String::new();
    std::io::stdin()
        .read_to_string(&mut text)
        .map_err(|e| format!("cannot read stdin: {e}"))?;
    Ok(text)
}

/// Checks that every row of `rows` has `width` finite values (`width_name` names the width in
/// the message, e.g. "nq").
pub fn check_rows(
    name: &str,
    rows: &[Vec<f64>],
    width: usize,
    width_name: &str,
) -> Result<(), String> {
    for (i, row) in rows.iter().enumerate() {
        if row.len() != width {
            return Err(format!(
                "{name}[{i}] has {} values, expected {width_name} = {width}",
                row.len()
            ));
        }
        if let Some(k) = row.iter().position(|v| !v.is_finite()) {
            return Err(format!("{name}[{i}][{k}] is not finite"));
        }
    }
    Ok(())
}

/// Ends a tool: prints `result`'s text on stdout (exit 0), or `tool: message` as one line on
/// stderr (exit 2, also when stdout cannot be written).
pub fn finish(tool: &str, result: Result<String, String>) -> ExitCode {
    match result {
        Ok(text) => {
            let mut stdout = std::io::stdout().lock();
            if writeln!(stdout, "{text}").is_err() {
                return ExitCode::from(2);
            }
            ExitCode::SUCCESS
        }
        Err(msg) => {
            eprintln!("{tool}: {}", msg.replace('\n', " "));
            ExitCode::from(2)
        }
    }
}

/// Whether the command line asks for help (`--help` or `-h` anywhere): the tool then prints
/// its help on stdout and exits 0 ([`print_help`]).
pub fn help_requested(args: &[String]) -> bool {
    args.iter().any(|a| a == "--help" || a == "-h")
}

/// Prints `text` (a tool's help) on stdout; exit 0.
pub fn print_help(text: &str) -> ExitCode {
    let mut stdout = std::io::stdout().lock();
    if writeln!(stdout, "{}", text.trim_end()).is_err() {
        return ExitCode::from(2);
    }
    ExitCode::SUCCESS
}
