//! What every pipeline binary shares: its `--config`/`--domain` options, one logging set-up and
//! one error report. (Binaries' side only: no stage library uses this module.)

use std::path::PathBuf;
use std::process::ExitCode;

use mimic_common::config::{ConfigError, PipelineConfig};

/// The options every pipeline process takes (`#[command(flatten)]`): which pipeline config and
/// which iceoryx2 domain, so that two pipelines on one machine never see each other.
#[derive(Debug, Clone, clap::Args)]
pub struct PipelineArgs {
    /// Pipeline config (topics, domain, queues).
    #[arg(long, default_value_os_t = PipelineConfig::default_path())]
    pub config: PathBuf,
    /// iceoryx2 domain: pipelines in different domains never see each other [default: $MIMIC_DOMAIN,
    /// else ipc.domain of the pipeline config].
    #[arg(long)]
    pub domain: Option<String>,
    /// Every frame through every stage, nothing dropped (sets ipc.every_frame; every process
    /// of the pipeline must be given it).
    #[arg(long)]
    pub every_frame: bool,
}

impl PipelineArgs {
    /// The pipeline config, validated, with the domain and every-frame overrides applied.
    pub fn load(&self) -> Result<PipelineConfig, ConfigError> {
        let mut cfg = PipelineConfig::load_with_overrides(Some(&self.config), self.domain.as_deref())?;
        cfg.ipc.every_frame |= self.every_frame;
        Ok(cfg)
    }
}

/// clap's parser of a rate or a duration that must be a finite number >= 0 (e.g. `--rate-fps`).
pub fn non_negative_f64(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        Ok(v) => Err(format!("{v} is not allowed: give a number >= 0")),
        Err(_) => Err(format!("{text:?} is not a number")),
    }
}

/// Set by `mimic launch` for the services whose logs it relays to a colour terminal.
pub const FORCE_COLOUR_ENV: &str = "CLICOLOR_FORCE";

/// Whether log lines on stderr carry colour codes: never with `NO_COLOR` set (to anything but
/// empty, as no-color.org asks), always with `CLICOLOR_FORCE` set (not `0`), else only when
/// stderr is a terminal (a redirected log gets plain text).
pub fn stderr_colour() -> bool {
    let set = |name: &str| std::env::var_os(name).is_some_and(|v| !v.is_empty() && v != "0");
    if std::env::var_os("NO_COLOR").is_some_and(|v| !v.is_empty()) {
        return false;
    }
    set(FORCE_COLOUR_ENV) || std::io::IsTerminal::is_terminal(&std::io::stderr())
}

/// Logs to stderr through `tracing`, filtered by `RUST_LOG` (default `info`), coloured only
/// where [`stderr_colour`] says.
pub fn init_logging() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_ansi(stderr_colour())
        .with_writer(std::io::stderr)
        .init();
}

/// An error with its chain of causes, `outer: cause: root cause`. A cause whose text the message
/// already holds is not repeated (many error types print their source in their own message).
pub fn error_report(error: &(dyn std::error::Error + 'static)) -> String {
    let mut message = error.to_string();
    let mut cause = error.source();
    while let Some(c) = cause {
        let text = c.to_string();
        if !message.contains(&text) {
            message.push_str(": ");
            message.push_str(&text);
        }
        cause = c.source();
    }
    message
}

/// The exit code of a process whose work returned `result`; an error is logged with its chain of
/// causes, so the user sees what failed and why.
pub fn exit_code<E: AsRef<dyn std::error::Error + 'static>>(result: Result<(), E>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{}", error_report(e.as_ref()));
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, thiserror::Error)]
    #[error("cannot read config file x.toml: {source}")]
    struct Outer {
        source: std::io::Error,
    }

    #[derive(Debug, thiserror::Error)]
    #[error("loading the pipeline")]
    struct Context {
        #[source]
        inner: Outer,
    }

    #[test]
    fn report_keeps_every_cause_once() {
        let e = Context { inner: Outer { source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file") } };
        assert_eq!(error_report(&e), "loading the pipeline: cannot read config file x.toml: no such file");
    }

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        pipeline: PipelineArgs,
    }

    #[test]
    fn the_domain_option_overrides_the_config_and_a_missing_config_is_named() {
        let cli = Cli::try_parse_from(["svc", "--domain", "args-test"]).unwrap();
        assert_eq!(cli.pipeline.load().unwrap().ipc.domain, "args-test");
        let cli = Cli::try_parse_from(["svc", "--config", "/nonexistent/pipeline.toml"]).unwrap();
        let e = cli.pipeline.load().unwrap_err().to_string();
        assert!(e.contains("/nonexistent/pipeline.toml"), "{e}");
    }
}
