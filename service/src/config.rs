//! `planner-service`'s settings: command-line flags, or a TOML file with the same keys (flags
//! win).

use std::path::{Path, PathBuf};

use clap::Parser;
use serde::Deserialize;

use crate::log::Limits;
use crate::server::Settings;

/// The planner as a long-running process: plan requests over iceoryx2 under NAME, weights
/// swapped live, every request logged.
#[derive(Debug, Parser, Default)]
#[command(name = "planner-service", version)]
pub struct Cli {
    /// Base name of the services (`NAME/plan`, `NAME/weights`, ...).
    #[arg(long)]
    pub name: Option<String>,
    /// Where accepted weights are persisted (a restart resumes with the last).
    #[arg(long)]
    pub state_dir: Option<PathBuf>,
    /// Where the episode log is written.
    #[arg(long)]
    pub log_dir: Option<PathBuf>,
    /// A JSON weight file to start with (and to read again on SIGHUP).
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// A TOML file with any of these settings.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Busy-poll for requests instead of waiting on events (a core is kept busy).
    #[arg(long)]
    pub spin: bool,
    /// Planning threads.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Seconds between stats lines.
    #[arg(long)]
    pub stats_every: Option<f64>,
    /// Requests that may wait while one is planned.
    #[arg(long)]
    pub queue: Option<usize>,
    /// Budget of a request that gives none, ms.
    #[arg(long)]
    pub default_budget_ms: Option<f64>,
    /// Run the planning threads under `SCHED_FIFO` at this priority (1..=99): ahead of every
    /// normal thread of their cores, the kernel's workers among them. The serving thread keeps
    /// it; the others hold it only while they plan. Needs CAP_SYS_NICE or an RLIMIT_RTPRIO;
    /// refused if not granted, and with `--spin`.
    #[arg(long)]
    pub rt_priority: Option<u8>,
    /// Lock every page of the process in memory (`mlockall`), so that none is paged out and
    /// read back from disk in the middle of a plan: code that has not run for a minute can be
    /// (DAMON's `pageout`, or memory pressure). The resident size grows to what the process
    /// maps. Needs CAP_IPC_LOCK or an RLIMIT_MEMLOCK above that (`ulimit -l unlimited`);
    /// refused at start if not granted.
    #[arg(long)]
    pub lock_memory: bool,
    /// Stop as on SIGTERM when the process that started this one dies, even by SIGKILL (for
    /// supervisors, benches and test harnesses: no service is left behind). With
    /// `=PID`, the starter's pid: if this process's parent is another by the time the watch is
    /// set, the starter died before it could be watched, and the service stops at once.
    #[arg(long, value_name = "PID", num_args = 0..=1, require_equals = true, default_missing_value = "0")]
    pub exit_with_parent: Option<u32>,
}

/// The keys a `--config` file may hold.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FileConfig {
    pub name: Option<String>,
    pub state_dir: Option<PathBuf>,
    pub log_dir: Option<PathBuf>,
    pub weights: Option<PathBuf>,
    pub spin: Option<bool>,
    pub threads: Option<usize>,
    pub stats_every: Option<f64>,
    pub queue: Option<usize>,
    pub per_client: Option<usize>,
    pub default_budget_ms: Option<f64>,
    pub max_budget_ms: Option<f64>,
    pub rt_priority: Option<u8>,
    pub lock_memory: Option<bool>,
    pub reserve_us: Option<u64>,
    pub log_segment_mb: Option<u64>,
    pub log_total_mb: Option<u64>,
    pub log_slots: Option<usize>,
    /// The planner's configuration (`planner::PlannerConfig`, every field); the default if absent.
    pub planner: Option<planner::PlannerConfig>,
}

/// Everything the service runs with.
#[derive(Debug, Clone)]
pub struct Config {
    pub name: String,
    pub state_dir: Option<PathBuf>,
    pub log_dir: Option<PathBuf>,
    pub weights: Option<PathBuf>,
    pub threads: usize,
    pub stats_every: f64,
    /// `--exit-with-parent`, and the starter's pid if it was given (`=PID`).
    pub exit_with_parent: bool,
    pub parent_pid: Option<u32>,
    /// `SCHED_FIFO` priority of the planning threads (`None`: the normal scheduler).
    pub rt_priority: Option<u8>,
    /// Lock the process's memory at start (`--lock-memory`).
    pub lock_memory: bool,
    pub settings: Settings,
    pub log: Limits,
    pub planner: planner::PlannerConfig,
}

/// A setting that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{path}: {reason}")]
    File { path: PathBuf, reason: String },
    #[error("--name is required (on the command line or in the config file)")]
    NoName,
    #[error("{0}")]
    Value(String),
}

impl Config {
    pub fn from_cli(cli: Cli) -> Result<Self, ConfigError> {
        let file = match &cli.config {
            Some(path) => read_file(path)?,
            None => FileConfig::default(),
        };
        let defaults = Settings::default();
        let limits = Limits::default();
        let ms = |v: f64, what: &str| -> Result<u64, ConfigError> {
            if v.is_finite() && v > 0.0 {
                Ok((v * 1000.0) as u64)
            } else {
                Err(ConfigError::Value(format!("{what} {v} must be positive")))
            }
        };
        let default_budget_us = match cli.default_budget_ms.or(file.default_budget_ms) {
            Some(v) => ms(v, "default_budget_ms")?,
            None => defaults.default_budget_us,
        };
        let max_budget_us = match file.max_budget_ms {
            Some(v) => ms(v, "max_budget_ms")?,
            None => defaults.max_budget_us,
        };
        let threads = cli.threads.or(file.threads).unwrap_or(2);
        if threads == 0 {
            return Err(ConfigError::Value("threads must be at least 1".into()));
        }
        let stats_every = cli.stats_every.or(file.stats_every).unwrap_or(10.0);
        if !(stats_every.is_finite() && stats_every > 0.0) {
            return Err(ConfigError::Value(format!("stats_every {stats_every} must be positive")));
        }
        let queue = cli.queue.or(file.queue).unwrap_or(defaults.queue).max(1);
        let spin = cli.spin || file.spin.unwrap_or(false);
        let rt_priority = cli.rt_priority.or(file.rt_priority);
        match rt_priority {
            Some(p) if !transport::sched::REALTIME_PRIORITIES.contains(&p) => {
                return Err(ConfigError::Value(format!("rt_priority {p} is outside 1..=99")));
            }
            // A real-time thread that never blocks keeps its core from everything else.
            Some(_) if spin => {
                return Err(ConfigError::Value(
                    "rt_priority with spin: a busy-polling real-time thread would hold its core".into(),
                ));
            }
            _ => {}
        }
        Ok(Config {
            name: cli.name.or(file.name).ok_or(ConfigError::NoName)?,
            state_dir: cli.state_dir.or(file.state_dir),
            log_dir: cli.log_dir.or(file.log_dir),
            weights: cli.weights.or(file.weights),
            threads,
            stats_every,
            exit_with_parent: cli.exit_with_parent.is_some(),
            parent_pid: cli.exit_with_parent.filter(|&p| p != 0),
            rt_priority,
            lock_memory: cli.lock_memory || file.lock_memory.unwrap_or(false),
            settings: Settings {
                queue,
                per_client: file.per_client.unwrap_or(defaults.per_client).max(1),
                default_budget_us,
                max_budget_us,
                reserve_us: file.reserve_us.unwrap_or(defaults.reserve_us),
                spin,
            },
            log: Limits {
                segment_bytes: file.log_segment_mb.map_or(limits.segment_bytes, |m| m << 20),
                total_bytes: file.log_total_mb.map_or(limits.total_bytes, |m| m << 20),
                slots: file.log_slots.unwrap_or(limits.slots).max(1),
            },
            planner: file.planner.unwrap_or_default(),
        })
    }
}

/// The planner configuration of a `--config` file (its `[planner]` table, or the default
/// without one): what `planner plan --config` plans with, so that it plans as a service
/// started with the same file.
pub fn planner_config_of(path: &Path) -> Result<planner::PlannerConfig, ConfigError> {
    Ok(read_file(path)?.planner.unwrap_or_default())
}

fn read_file(path: &Path) -> Result<FileConfig, ConfigError> {
    let text =
        std::fs::read_to_string(path).map_err(|e| ConfigError::File { path: path.into(), reason: e.to_string() })?;
    toml::from_str(&text).map_err(|e| ConfigError::File { path: path.into(), reason: e.to_string() })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(serde::Serialize)]
    struct Wrapper {
        planner: planner::PlannerConfig,
    }

    #[test]
    fn flags_win_over_the_file_and_bad_values_are_errors() {
        let dir = std::env::temp_dir().join(format!("planner-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("s.toml");
        std::fs::write(&path, "name = \"from-file\"\nthreads = 1\nqueue = 3\nlog_total_mb = 5\n").unwrap();
        let cli = Cli { config: Some(path.clone()), threads: Some(2), ..Cli::default() };
        let c = Config::from_cli(cli).unwrap();
        assert_eq!((c.name.as_str(), c.threads, c.settings.queue, c.log.total_bytes), ("from-file", 2, 3, 5 << 20));
        assert!(!c.lock_memory);
        let locked = |file: &str, flag: bool| {
            std::fs::write(&path, file).unwrap();
            Config::from_cli(Cli { config: Some(path.clone()), lock_memory: flag, ..Cli::default() })
                .unwrap()
                .lock_memory
        };
        assert!(locked("name = \"l\"\nlock_memory = true\n", false));
        assert!(locked("name = \"l\"\n", true));
        assert!(!locked("name = \"l\"\nlock_memory = false\n", false));
        let mut with_planner = String::from("name = \"p\"\n");
        with_planner.push_str(
            &toml::to_string(&Wrapper { planner: planner::PlannerConfig { horizon: 3.0, ..Default::default() } })
                .unwrap(),
        );
        std::fs::write(&path, with_planner).unwrap();
        let c = Config::from_cli(Cli { config: Some(path.clone()), ..Cli::default() }).unwrap();
        assert_eq!(c.planner.horizon, 3.0);
        std::fs::write(&path, "nmae = \"typo\"\n").unwrap();
        let cli = Cli { config: Some(path.clone()), ..Cli::default() };
        assert!(matches!(Config::from_cli(cli), Err(ConfigError::File { .. })));
        assert!(matches!(Config::from_cli(Cli::default()), Err(ConfigError::NoName)));
        let cli = Cli { name: Some("x".into()), default_budget_ms: Some(-1.0), ..Cli::default() };
        assert!(matches!(Config::from_cli(cli), Err(ConfigError::Value(_))));
        let rt = |p: u8, spin: bool| {
            Config::from_cli(Cli { name: Some("x".into()), rt_priority: Some(p), spin, ..Cli::default() })
        };
        assert_eq!(rt(10, false).unwrap().rt_priority, Some(10));
        assert!(matches!(rt(0, false), Err(ConfigError::Value(_))));
        assert!(matches!(rt(100, false), Err(ConfigError::Value(_))));
        assert!(matches!(rt(10, true), Err(ConfigError::Value(_))));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
