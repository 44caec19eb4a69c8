//! The `ryolo` command line: detect, eval, serve, label (`cli/` holds each subcommand).

mod cli;

use clap::Parser;
use cli::{Cli, Cmd};
use ryolo::pipeline::Config;
use std::process::ExitCode;

fn main() -> ExitCode {
    let cli = Cli::parse();
    let r = match cli.cmd {
        Cmd::Detect(a) => cli::detect::detect(a).map(|_| ExitCode::SUCCESS),
        Cmd::Eval(a) => cli::eval::eval(a).map(|_| ExitCode::SUCCESS),
        Cmd::Serve(a) => cli::serve::serve(a),
        Cmd::Label(a) => cli::label::label(a),
        Cmd::Track(a) => cli::track::track(a).map(|_| ExitCode::SUCCESS),
        Cmd::EvalTrack(a) => cli::track::eval_track(a).map(|_| ExitCode::SUCCESS),
        Cmd::Healthcheck(a) => cli::health::healthcheck(a),
        Cmd::Params(a) => {
            if a.markdown {
                print!("{}", Config::markdown_table());
            } else {
                print!("{}", Config::help());
            }
            Ok(ExitCode::SUCCESS)
        }
    };
    match r {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
