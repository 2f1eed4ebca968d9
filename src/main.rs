use clap::Parser;
use labeler::cli::Cli;
use labeler::error::{exit, Outcome};

fn main() {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            // clap prints help/version to stdout with exit 0, usage errors to stderr with 2.
            let code = if e.use_stderr() {
                exit::USAGE
            } else {
                exit::OK
            };
            let _ = e.print();
            std::process::exit(code);
        }
    };
    labeler::cli::init_logging(cli.verbose);
    let code = match labeler::cli::run(cli) {
        Ok(Outcome::Ok) => exit::OK,
        Ok(Outcome::DataLoss) => exit::DATA_LOSS,
        Err(e) => {
            eprintln!("error: {e:#}");
            if e.downcast_ref::<labeler::cli::UsageError>().is_some() {
                exit::USAGE
            } else {
                exit::ERROR
            }
        }
    };
    std::process::exit(code);
}
