//! The `rotorwatch` command line: parses arguments, sets up logging, runs one command and maps
//! errors to a message and a non-zero exit code.

mod cmd;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "rotorwatch",
    version,
    about = "Live shaft-crack monitoring for rotating machinery (CEEMDAN-CWT)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the daemon: twin or replay source, CEEMDAN-CWT workers, baseline tracking, alerts.
    Run(cmd::run::RunArgs),
    /// Validate a daemon configuration file (the same checks as start-up).
    CheckConfig(cmd::run::CheckConfigArgs),
    /// Print the alerts of a running daemon (another process), as JSON lines.
    Alerts(cmd::alerts::AlertsArgs),
    /// Follow many rigs over Zenoh: one line per alert, a table of rig states, an MCAP historian.
    Fleet(cmd::fleet::FleetArgs),
    /// Publish a recording or the twin as live frames on rotorwatch/<rig>/frames (a stand-in DAQ).
    Feed(cmd::feed::FeedArgs),
    /// Decompose the built-in rotor demo window and show the rotor band.
    Demo(cmd::demo::RunArgs),
    /// Decompose a signal file window by window with EMD, CEEMDAN or improved CEEMDAN.
    Decompose(cmd::decompose::DecomposeArgs),
    /// Per window: rotor band, and 1X..4X from the raw FFT and from CEEMDAN-CWT.
    Analyze(cmd::analyze::AnalyzeArgs),
    /// The bare amplitude-true CWT of a signal file.
    Cwt(cmd::cwt::CwtArgs),
    /// Import a CSV, WAV or MATLAB .mat recording into MCAP, resampled.
    Import(cmd::recording::ImportArgs),
    /// Channels, rates, durations, gaps, speed range and problems of an MCAP recording.
    Inspect(cmd::recording::InspectArgs),
    /// Export one channel of an MCAP recording as CSV or .npy, or a results topic (the 1X/2X
    /// trend, orders, transients, alerts) of a run as CSV.
    Export(cmd::recording::ExportArgs),
    /// Run a twin scenario and record it as MCAP (disk-2 x/y, bearing acceleration, speed, keyphasor).
    Simulate(cmd::simulate::SimulateArgs),
    /// The digital twin's rotor model: modes, bearings, statics, orbits.
    #[command(subcommand)]
    Twin(cmd::twin::TwinCommand),
    /// PNG figures and an index.html for a run directory.
    Report(cmd::report::ReportArgs),
    /// One kind of figure of a run directory (trend, polar, bode, waterfall, scalogram, imfs,
    /// orbit, envelope) as PNGs, for every channel or one.
    Plot(cmd::figures::PlotArgs),
    /// Detection-quality studies on twin scenarios.
    #[command(subcommand)]
    Study(cmd::study::StudyCommand),
    /// The crack depth a run's raised crack alert points to, from the twin's sensitivity table.
    Estimate(cmd::study::EstimateArgs),
    /// Benchmarks that print real-time figures.
    #[command(subcommand)]
    Bench(cmd::bench::BenchCommand),
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("ROTORWATCH_LOG")
                .unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        // No colour codes in journald or a log file.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let cli = Cli::parse();
    // Rust ignores SIGPIPE, so printing to a closed pipe (`| head`) would panic; a one-shot
    // command ends quietly instead, as Unix tools do. The daemon and the feeder keep it ignored:
    // their stdout closing must not stop them.
    if !matches!(
        cli.command,
        Command::Run(_) | Command::Feed(_) | Command::Fleet(_)
    ) {
        // SAFETY: setting a signal disposition to the default has no preconditions.
        unsafe {
            libc::signal(libc::SIGPIPE, libc::SIG_DFL);
        }
    }
    let result = match cli.command {
        Command::Run(a) => cmd::run::run(a),
        Command::CheckConfig(a) => cmd::run::check_config(a),
        Command::Alerts(a) => cmd::alerts::run(a),
        Command::Fleet(a) => cmd::fleet::run(a),
        Command::Feed(a) => cmd::feed::run(a),
        Command::Demo(a) => cmd::demo::run(a),
        Command::Decompose(a) => cmd::decompose::run(a),
        Command::Analyze(a) => cmd::analyze::run(a),
        Command::Cwt(a) => cmd::cwt::run(a),
        Command::Import(a) => cmd::recording::import(a),
        Command::Inspect(a) => cmd::recording::inspect_cmd(a),
        Command::Export(a) => cmd::recording::export(a),
        Command::Simulate(a) => cmd::simulate::simulate(a),
        Command::Twin(t) => cmd::twin::run(t),
        Command::Report(a) => cmd::report::run(a),
        Command::Plot(a) => cmd::figures::plot_cmd(a),
        Command::Study(s) => cmd::study::run(s),
        Command::Estimate(a) => cmd::study::estimate(a),
        Command::Bench(b) => cmd::bench::run(b),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            e.downcast_ref::<cmd::Exit>()
                .map_or(ExitCode::FAILURE, |x| ExitCode::from(x.code))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    /// Every option that takes a number has a documented range (its parser is
    /// `cmd::InRange`, which `--help` shows), and NaN, infinity and huge values are usage errors.
    #[test]
    fn every_number_option_has_a_range_and_refuses_nan_and_huge_values() {
        fn walk(c: &clap::Command, path: Vec<String>, checked: &mut usize) {
            for a in c.get_arguments() {
                let t = a.get_value_parser().type_id();
                let float = t == std::any::TypeId::of::<f64>();
                let whole = [
                    std::any::TypeId::of::<usize>(),
                    std::any::TypeId::of::<u64>(),
                    std::any::TypeId::of::<u32>(),
                ]
                .iter()
                .any(|id| t == *id);
                if !(float || whole) || a.get_long().is_none() {
                    continue;
                }
                let long = format!("--{}", a.get_long().unwrap());
                let range: Vec<String> = a
                    .get_possible_values()
                    .iter()
                    .map(|p| p.get_name().to_string())
                    .collect();
                assert!(
                    range.len() == 1 && range[0].contains("..="),
                    "{} {long}: no documented range ({range:?})",
                    path.join(" ")
                );
                let bad: &[&str] = if float {
                    &["nan", "inf", "1e308"]
                } else {
                    &["18446744073709551616", "-1"]
                };
                for v in bad {
                    let argv = path.iter().cloned().chain([format!("{long}={v}")]);
                    let e = Cli::try_parse_from(argv)
                        .err()
                        .unwrap_or_else(|| panic!("{} {long} {v} parses", path.join(" ")));
                    // Checked as parsed, before any missing positional argument.
                    assert!(
                        matches!(
                            e.kind(),
                            clap::error::ErrorKind::ValueValidation
                                | clap::error::ErrorKind::InvalidValue
                        ),
                        "{} {long} {v}: {e}",
                        path.join(" ")
                    );
                }
                *checked += 1;
            }
            for s in c.get_subcommands() {
                let mut p = path.clone();
                p.push(s.get_name().to_string());
                walk(s, p, checked);
            }
        }
        let mut checked = 0;
        walk(&Cli::command(), vec!["rotorwatch".into()], &mut checked);
        assert!(checked > 40, "{checked} number options");
    }
}
