//! The services as supervised child processes: what `attitude launch` is, and what `attitude
//! run` runs on.
//!
//! - **Start** in the order logger, (other consumers), fuser, imu-reader: consumers first, so
//!   that the first sample already has its subscribers.
//! - **Supervise**: a child that dies is restarted after a back-off that doubles from
//!   `restart_backoff_s` up to `restart_backoff_max_s` (and falls back once the child has run
//!   for `stable_after_s`); after `max_restarts` restarts within `restart_window_s` the service
//!   is given up. The other services keep running all along: iceoryx2 does not tie a publisher
//!   to its subscribers, so the fuser goes on publishing while the logger is down.
//! - **Stop** in the order of the data: imu-reader, fuser, (other consumers), logger, each
//!   asked with SIGTERM and waited for, so that what one has published is drained by the next
//!   before that one is asked to stop. Nothing published is lost at the end.
//! - **Never outlived**: every child has `PR_SET_PDEATHSIG` = SIGTERM, so a supervisor killed
//!   with SIGKILL still takes its children with it (and each stops as on a SIGTERM: the logger
//!   closes its file).
//! - **No file for the configuration**: each child reads the effective configuration (TOML)
//!   from a pipe on its stdin (`--config -`): nothing in a shared temporary directory that
//!   another local user could plant or read.
//!
//! The imu-reader ending by itself with status 0 (its duration, the end of a replay) is the end
//! of the session: the others are stopped in order and the supervisor returns.

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use shared::config::ConfigError;
use std::ffi::OsString;
use std::io::Write;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// How often children and signals are looked at.
const POLL: Duration = Duration::from_millis(20);

/// Restart policy (`[supervisor]` in the TOML file).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RestartPolicy {
    /// Wait before the first restart of a service, s. Default 0.25; range 0–60.
    pub restart_backoff_s: f64,
    /// The back-off doubles with each restart up to this, s. Default 10; range ≥ the first.
    pub restart_backoff_max_s: f64,
    /// A child that has run this long is stable again: its next restart waits the first
    /// back-off. Default 30 s; range 0.001–86400.
    pub stable_after_s: f64,
    /// Give a service up after this many restarts within `restart_window_s`. Default 10;
    /// range ≥ 0 (0: never restart).
    pub max_restarts: u32,
    /// The window of `max_restarts`, s. Default 120; range 0.001–86400.
    pub restart_window_s: f64,
    /// How long a stopping child may take after SIGTERM before it is killed, s. Default 20;
    /// range 0.001–3600.
    pub stop_timeout_s: f64,
}

impl Default for RestartPolicy {
    fn default() -> Self {
        Self {
            restart_backoff_s: 0.25,
            restart_backoff_max_s: 10.0,
            stable_after_s: 30.0,
            max_restarts: 10,
            restart_window_s: 120.0,
            stop_timeout_s: 20.0,
        }
    }
}

impl RestartPolicy {
    /// Checks every value's range; the message names the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        use shared::config::seconds;
        seconds(
            "supervisor.restart_backoff_s",
            self.restart_backoff_s,
            0.0,
            60.0,
            "must be 0–60 s",
        )?;
        seconds(
            "supervisor.restart_backoff_max_s",
            self.restart_backoff_max_s,
            self.restart_backoff_s,
            3600.0,
            "must be from restart_backoff_s to 3600 s",
        )?;
        let day = "must be 0.001–86400 s";
        seconds(
            "supervisor.stable_after_s",
            self.stable_after_s,
            1e-3,
            86_400.0,
            day,
        )?;
        seconds(
            "supervisor.restart_window_s",
            self.restart_window_s,
            1e-3,
            86_400.0,
            day,
        )?;
        seconds(
            "supervisor.stop_timeout_s",
            self.stop_timeout_s,
            1e-3,
            3600.0,
            "must be 0.001–3600 s",
        )?;
        Ok(())
    }

    /// The wait before restart number `n` (1 = the first) in a row.
    pub fn backoff(&self, n: u32) -> Duration {
        let doubled = self.restart_backoff_s * 2f64.powi(n.saturating_sub(1).min(30) as i32);
        shared::config::duration_s(doubled.min(self.restart_backoff_max_s))
    }
}

/// Builds the extra command-line arguments of a service's start number `start` (0 = first).
pub type ArgsFor = Box<dyn Fn(u32) -> Vec<OsString>>;

/// One service to supervise: the subcommand of this binary that runs it, and its arguments.
pub struct ServiceSpec {
    /// The subcommand (`logger`, `fuser`, `imu-reader`, …), also its name in messages.
    pub name: &'static str,
    /// Extra arguments for start number `n` (0 = first start, then restarts).
    pub args: ArgsFor,
    /// Its normal end (status 0, unasked) ends the whole session: the sample source.
    pub ends_session: bool,
}

impl ServiceSpec {
    /// A service with the same arguments on every start.
    pub fn new(name: &'static str, ends_session: bool) -> Self {
        Self {
            name,
            args: Box::new(|_| Vec::new()),
            ends_session,
        }
    }
}

/// What happened to one service.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ServiceReport {
    /// The service's name.
    pub name: String,
    /// Times it was restarted.
    pub restarts: u32,
    /// Each unexpected end: how it ended.
    pub failures: Vec<String>,
    /// It failed too often and was given up.
    pub given_up: bool,
    /// It was given up at once because it exited with a permanent error: this exit code
    /// ([`shared::exit::USAGE`] or [`shared::exit::INPUT`]).
    pub permanent_exit: Option<u8>,
    /// How its last process ended when stopped.
    pub final_status: Option<String>,
}

/// How a supervised session ended.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Outcome {
    /// Per service, in start order.
    pub services: Vec<ServiceReport>,
    /// The session ended because a signal (SIGINT, SIGTERM) asked for it.
    pub stopped_on_request: bool,
}

impl Outcome {
    /// The services that were restarted or given up, as one line each.
    pub fn incidents(&self) -> Vec<String> {
        self.services
            .iter()
            .filter(|s| s.restarts > 0 || s.given_up)
            .map(|s| {
                let mut line = format!(
                    "{} restarted {} time{}",
                    s.name,
                    s.restarts,
                    if s.restarts == 1 { "" } else { "s" }
                );
                if s.given_up {
                    line.push_str(", then given up");
                }
                if !s.failures.is_empty() {
                    line.push_str(&format!(" ({})", s.failures.join("; ")));
                }
                line
            })
            .collect()
    }

    /// The exit code of the first service given up for a permanent error (a refused
    /// configuration, an input it cannot work with), if any: what the whole session exits with.
    pub fn permanent_exit(&self) -> Option<u8> {
        self.services.iter().find_map(|s| s.permanent_exit)
    }

    /// Services that were given up, or whose last process did not end well.
    pub fn failed(&self) -> Vec<String> {
        // A permanent error is the whole story: the others were stopped because of it (and
        // one stopped while starting up may say so with its own status).
        let permanent = self.permanent_exit().is_some();
        self.services
            .iter()
            .filter(|s| !permanent || s.permanent_exit.is_some())
            .filter_map(|s| {
                if let Some(code) = s.permanent_exit {
                    Some(format!(
                        "{} cannot work with this {} (exit status {code}): not restarted",
                        s.name,
                        if code == shared::exit::USAGE {
                            "configuration"
                        } else {
                            "input"
                        }
                    ))
                } else if s.given_up {
                    Some(format!(
                        "{} was given up after {} restarts",
                        s.name, s.restarts
                    ))
                } else {
                    s.final_status
                        .as_ref()
                        .filter(|st| st.as_str() != "exit status: 0")
                        .map(|st| format!("{} ended with {st}", s.name))
                }
            })
            .collect()
    }
}

/// A session that ended because a service failed; `code` is what the command exits with (a
/// permanent error's own code, else [`shared::exit::FAILURE`]).
#[derive(Debug)]
pub struct SessionFailed {
    /// Each failed service, in words.
    pub message: String,
    /// The exit code.
    pub code: u8,
}

/// A permanent error's own code, else a failure.
impl shared::exit::ExitStatus for SessionFailed {
    fn exit_code(&self) -> Option<u8> {
        Some(self.code)
    }
}

impl std::fmt::Display for SessionFailed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for SessionFailed {}

impl SessionFailed {
    /// The failure of `outcome`, if any service failed.
    pub fn of(outcome: &Outcome) -> Option<Self> {
        let failed = outcome.failed();
        (!failed.is_empty()).then(|| Self {
            message: failed.join("; "),
            code: outcome.permanent_exit().unwrap_or(shared::exit::FAILURE),
        })
    }
}

/// The processes of one pipeline under supervision.
pub struct Supervisor {
    exe: PathBuf,
    config_toml: String,
    policy: RestartPolicy,
    services: Vec<Supervised>,
    /// Restart services that die (`launch`, `run`); false only in tests of the plain order.
    pub restart: bool,
}

struct Supervised {
    spec: ServiceSpec,
    child: Option<Child>,
    started_at: Instant,
    starts: u32,
    /// Restarts in a row without a stable run, for the back-off.
    in_a_row: u32,
    recent_restarts: Vec<Instant>,
    restart_at: Option<Instant>,
    report: ServiceReport,
}

impl Supervisor {
    /// A supervisor of `services` (in start order), each given `config_toml` on its stdin.
    pub fn new(
        config_toml: String,
        policy: RestartPolicy,
        services: Vec<ServiceSpec>,
    ) -> Result<Self> {
        let exe =
            std::env::current_exe().context("cannot find this executable to start the services")?;
        let services = services
            .into_iter()
            .map(|spec| Supervised {
                report: ServiceReport {
                    name: spec.name.to_owned(),
                    ..ServiceReport::default()
                },
                spec,
                child: None,
                started_at: Instant::now(),
                starts: 0,
                in_a_row: 0,
                recent_restarts: Vec::new(),
                restart_at: None,
            })
            .collect();
        Ok(Self {
            exe,
            config_toml,
            policy,
            services,
            restart: true,
        })
    }

    /// The pids of the running children, by service name.
    pub fn pids(&self) -> Vec<(&'static str, u32)> {
        self.services
            .iter()
            .filter_map(|s| s.child.as_ref().map(|c| (s.spec.name, c.id())))
            .collect()
    }

    /// Starts every service in order; on a failure to start one, stops those already started.
    pub fn start(&mut self) -> Result<()> {
        for i in 0..self.services.len() {
            if let Err(e) = self.spawn(i) {
                self.stop_all();
                return Err(e);
            }
        }
        Ok(())
    }

    fn spawn(&mut self, i: usize) -> Result<()> {
        let s = &mut self.services[i];
        let mut cmd = Command::new(&self.exe);
        cmd.arg(s.spec.name)
            .arg("--config")
            .arg("-")
            .args((s.spec.args)(s.starts))
            .stdin(Stdio::piped())
            // Its own process group: a Ctrl-C on the terminal reaches the supervisor alone,
            // which then stops the children in order.
            .process_group(0);
        let parent = std::process::id();
        // SAFETY: only async-signal-safe calls (prctl, getppid, raise) between fork and exec.
        unsafe {
            cmd.pre_exec(move || {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM as libc::c_ulong) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                // The parent may have died between fork and prctl: then no signal would come.
                if libc::getppid() as u32 != parent {
                    libc::raise(libc::SIGTERM);
                }
                Ok(())
            })
        };
        let mut child = cmd
            .spawn()
            .with_context(|| format!("cannot start the {} process", s.spec.name))?;
        if let Some(mut stdin) = child.stdin.take() {
            // A child that dies before reading its configuration is seen as a death below.
            if let Err(e) = stdin.write_all(self.config_toml.as_bytes()) {
                tracing::warn!("cannot give {} its configuration: {e}", s.spec.name);
            }
        }
        tracing::debug!(
            pid = child.id(),
            start = s.starts,
            "{} started",
            s.spec.name
        );
        s.child = Some(child);
        s.started_at = Instant::now();
        s.starts += 1;
        Ok(())
    }

    /// Supervises until the source ends, a signal asks to stop (`stop_requested` returning true
    /// after waiting up to the given time), a service exits with a permanent error
    /// ([`shared::exit::USAGE`], [`shared::exit::INPUT`]), or — when `give_up_ends` — a
    /// service is given up.
    /// Then stops everything in order.
    pub fn supervise(
        &mut self,
        mut stop_requested: impl FnMut(Duration) -> bool,
        give_up_ends: bool,
    ) -> Result<Outcome> {
        let mut stopped_on_request = false;
        'session: loop {
            let now = Instant::now();
            for i in 0..self.services.len() {
                if let Some(status) = self.poll_child(i)? {
                    let s = &mut self.services[i];
                    if s.spec.ends_session && status.success() {
                        tracing::info!("{} finished", s.spec.name);
                        s.report.final_status = Some(status.to_string());
                        break 'session;
                    }
                    let how = describe(&status);
                    tracing::error!("{} {how}", s.spec.name);
                    s.report.failures.push(how);
                    // A permanent error ends `launch` too: it would end every restart the
                    // same way, and without it the pipeline does nothing (exit 5 or 2 tells
                    // systemd not to start it again either).
                    let restarted = self.schedule_restart(i, &status, now);
                    let permanent = self.services[i].report.permanent_exit.is_some();
                    if !restarted && (give_up_ends || permanent) {
                        break 'session;
                    }
                }
                let s = &mut self.services[i];
                if s.restart_at.is_some_and(|at| now >= at) {
                    s.restart_at = None;
                    s.report.restarts += 1;
                    tracing::warn!("restarting {} (restart {})", s.spec.name, s.report.restarts);
                    if let Err(e) = self.spawn(i) {
                        tracing::error!("{e:#}");
                        let s = &mut self.services[i];
                        s.report.failures.push(format!("{e:#}"));
                        if !self.schedule_restart(i, &ExitStatus::from_raw(1 << 8), now)
                            && give_up_ends
                        {
                            break 'session;
                        }
                    }
                }
            }
            if stop_requested(POLL) {
                tracing::info!("stopping on request");
                stopped_on_request = true;
                break;
            }
        }
        self.stop_all();
        Ok(Outcome {
            services: self.services.iter().map(|s| s.report.clone()).collect(),
            stopped_on_request,
        })
    }

    /// The child's status if it has just ended (and forgets the process).
    fn poll_child(&mut self, i: usize) -> Result<Option<ExitStatus>> {
        let s = &mut self.services[i];
        let Some(child) = s.child.as_mut() else {
            return Ok(None);
        };
        let status = child
            .try_wait()
            .with_context(|| format!("cannot watch the {} process", s.spec.name))?;
        if status.is_some() {
            s.child = None;
        }
        Ok(status)
    }

    /// Schedules a restart of service `i` after its death; false when it is given up instead.
    fn schedule_restart(&mut self, i: usize, status: &ExitStatus, now: Instant) -> bool {
        let policy = self.policy;
        let s = &mut self.services[i];
        // A bad configuration, or an input the service cannot work with (a damaged recording,
        // a missing port), fails the same way every time: no use restarting it.
        let permanent = status
            .code()
            .and_then(|c| u8::try_from(c).ok())
            .filter(|&c| c == shared::exit::USAGE || c == shared::exit::INPUT);
        let hopeless = permanent.is_some();
        s.report.permanent_exit = s.report.permanent_exit.or(permanent);
        let window = shared::config::duration_s(policy.restart_window_s);
        s.recent_restarts
            .retain(|t| now.duration_since(*t) < window);
        if !self.restart || hopeless || s.recent_restarts.len() as u32 >= policy.max_restarts {
            s.report.given_up = true;
            tracing::error!(
                "{} is given up ({})",
                s.spec.name,
                if permanent == Some(shared::exit::USAGE) {
                    "its configuration is wrong".to_owned()
                } else if hopeless {
                    "it cannot work with its input".to_owned()
                } else {
                    format!(
                        "{} restarts within {} s",
                        s.recent_restarts.len(),
                        policy.restart_window_s
                    )
                }
            );
            return false;
        }
        if s.started_at.elapsed() >= shared::config::duration_s(policy.stable_after_s) {
            s.in_a_row = 0;
        }
        s.in_a_row += 1;
        s.recent_restarts.push(now);
        let wait = policy.backoff(s.in_a_row);
        tracing::info!("{} restarts in {wait:?}", s.spec.name);
        s.restart_at = Some(now + wait);
        true
    }

    /// Stops every running child in the order of the data (the reverse of the start order),
    /// each after the one before it has ended.
    pub fn stop_all(&mut self) {
        let timeout = shared::config::duration_s(self.policy.stop_timeout_s);
        for s in self.services.iter_mut().rev() {
            let Some(mut child) = s.child.take() else {
                // Dead and waiting for its restart (or given up): it ends down.
                if s.restart_at.take().is_some() || s.report.given_up {
                    let last = s.report.failures.last().cloned().unwrap_or_default();
                    s.report.final_status = Some(format!("down ({last})"));
                }
                continue;
            };
            s.restart_at = None;
            // SAFETY: kill(2) on a child we have not reaped yet, so the pid is still ours.
            unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
            let status = wait_or_kill(&mut child, s.spec.name, timeout);
            s.report.final_status = Some(match status {
                Ok(st) => st.to_string(),
                Err(e) => format!("unknown ({e})"),
            });
        }
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        self.stop_all();
    }
}

/// How a child ended, in words.
fn describe(status: &ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(0), _) => "exited with status 0 without being asked to".to_owned(),
        (Some(code), _) => format!("exited with status {code}"),
        (None, Some(sig)) => format!("was killed by signal {sig} ({})", signal_name(sig)),
        _ => status.to_string(),
    }
}

fn signal_name(sig: i32) -> &'static str {
    match sig {
        libc::SIGKILL => "SIGKILL",
        libc::SIGTERM => "SIGTERM",
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGABRT => "SIGABRT",
        libc::SIGINT => "SIGINT",
        libc::SIGBUS => "SIGBUS",
        libc::SIGXFSZ => "SIGXFSZ",
        _ => "signal",
    }
}

fn wait_or_kill(child: &mut Child, name: &str, timeout: Duration) -> std::io::Result<ExitStatus> {
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait()? {
            return Ok(status);
        }
        if start.elapsed() > timeout {
            tracing::error!("{name} did not stop within {timeout:?}: killing it");
            let _ = child.kill();
            return child.wait();
        }
        std::thread::sleep(POLL);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_backoff_doubles_up_to_its_limit() {
        let p = RestartPolicy::default();
        assert_eq!(p.backoff(1), Duration::from_millis(250));
        assert_eq!(p.backoff(2), Duration::from_millis(500));
        assert_eq!(p.backoff(3), Duration::from_secs(1));
        assert_eq!(p.backoff(7), Duration::from_secs(10));
        assert_eq!(p.backoff(1000), Duration::from_secs(10));
    }

    #[test]
    fn out_of_range_policies_are_refused_by_key() {
        let bad = RestartPolicy {
            restart_backoff_max_s: 0.1,
            ..RestartPolicy::default()
        };
        let e = bad.validate().unwrap_err().to_string();
        assert!(e.contains("supervisor.restart_backoff_max_s"), "{e}");
        let bad = RestartPolicy {
            stop_timeout_s: f64::NAN,
            ..RestartPolicy::default()
        };
        assert!(bad
            .validate()
            .unwrap_err()
            .to_string()
            .contains("stop_timeout_s"));
        assert!(RestartPolicy::default().validate().is_ok());
    }
}
