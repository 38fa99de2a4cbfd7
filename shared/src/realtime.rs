//! Real-time scheduling for the latency-critical processes (reader, fuser): a SCHED_FIFO
//! priority and a CPU set, as flight-control companion computers deploy them. Both are
//! optional; a process that may not use them (no CAP_SYS_NICE, a CPU that does not exist)
//! gets an error that says why and what to do.

use serde::{Deserialize, Serialize};

/// `[reader.realtime]` / `[fuser.realtime]` in the TOML file.
///
/// ```toml
/// [fuser.realtime]
/// priority = 80   # SCHED_FIFO 1–90; absent = normal scheduling
/// cpus = [1]      # pin to these CPUs; empty = anywhere
/// ```
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealtimeConfig {
    /// SCHED_FIFO priority, 1–90. Default: none (normal scheduling).
    pub priority: Option<u8>,
    /// CPUs to run on. Default: empty (any).
    pub cpus: Vec<usize>,
}

impl RealtimeConfig {
    /// Applies the settings to the calling thread; see [`apply`].
    pub fn apply(&self) -> Result<(), RealtimeError> {
        apply(self.priority, &self.cpus)
    }

    /// Checks what can be checked before the process starts: the priority's range and CPUs
    /// that exist. `section` names the table in errors (`fuser.realtime`).
    pub fn validate(&self, section: &'static str) -> Result<(), crate::config::ConfigError> {
        if let Some(p) = self.priority {
            if !(1..=MAX_PRIORITY).contains(&p) {
                return Err(crate::config::ConfigError::OutOfRange {
                    key: section,
                    value: format!("priority = {p}"),
                    expected: "a priority from 1 to 90",
                });
            }
        }
        // SAFETY: sysconf has no preconditions.
        let online = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_CONF) }.max(1) as usize;
        if self.cpus.iter().any(|c| *c >= online) {
            return Err(crate::config::ConfigError::OutOfRange {
                key: section,
                value: format!("cpus = {:?}", self.cpus),
                expected: if online == 1 {
                    "CPU 0 (this machine has one)"
                } else {
                    "CPUs this machine has (numbered from 0)"
                },
            });
        }
        Ok(())
    }

    /// Whether anything is asked for.
    pub fn is_set(&self) -> bool {
        self.priority.is_some() || !self.cpus.is_empty()
    }
}

/// Highest SCHED_FIFO priority accepted (Linux allows 1–99; 99 would starve kernel threads).
pub const MAX_PRIORITY: u8 = 90;

/// Why real-time settings could not be applied.
#[derive(Debug, thiserror::Error)]
pub enum RealtimeError {
    /// The priority is out of range.
    #[error("realtime_priority = {0} is out of range: expected 1 to {MAX_PRIORITY}")]
    Priority(u8),
    /// The kernel refused SCHED_FIFO.
    #[error("cannot switch to SCHED_FIFO priority {priority}: {source} (needs root, CAP_SYS_NICE or an rtprio limit: `ulimit -r`, LimitRTPRIO= in systemd)")]
    Scheduler {
        /// The priority asked for.
        priority: u8,
        /// The OS error.
        source: std::io::Error,
    },
    /// A CPU index is beyond what the set can hold.
    #[error("cpu {0} is out of range")]
    Cpu(usize),
    /// The kernel refused the CPU set.
    #[error("cannot pin to CPUs {cpus:?}: {source}")]
    Affinity {
        /// The CPUs asked for.
        cpus: Vec<usize>,
        /// The OS error.
        source: std::io::Error,
    },
}

// Unchanged, it fails the same way again: bad usage, not restarted.
impl crate::exit::ExitStatus for RealtimeError {
    fn exit_code(&self) -> Option<u8> {
        Some(crate::exit::USAGE)
    }
}

/// Pins the calling thread to `cpus` (when not empty), then switches it to SCHED_FIFO at
/// `priority` (when given). Call it once the process is set up, before its data path starts.
pub fn apply(priority: Option<u8>, cpus: &[usize]) -> Result<(), RealtimeError> {
    if !cpus.is_empty() {
        // SAFETY: cpu_set_t is plain data; CPU_ZERO/CPU_SET write inside it, and the index is
        // checked against its capacity first.
        let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
        let capacity = 8 * std::mem::size_of::<libc::cpu_set_t>();
        for &cpu in cpus {
            if cpu >= capacity {
                return Err(RealtimeError::Cpu(cpu));
            }
            unsafe { libc::CPU_SET(cpu, &mut set) };
        }
        // SAFETY: pid 0 = the calling thread; `set` lives across the call.
        let rc = unsafe { libc::sched_setaffinity(0, std::mem::size_of_val(&set), &set) };
        if rc != 0 {
            return Err(RealtimeError::Affinity {
                cpus: cpus.to_vec(),
                source: std::io::Error::last_os_error(),
            });
        }
    }
    if let Some(priority) = priority {
        if !(1..=MAX_PRIORITY).contains(&priority) {
            return Err(RealtimeError::Priority(priority));
        }
        let param = libc::sched_param {
            sched_priority: i32::from(priority),
        };
        // SAFETY: pid 0 = the calling thread; `param` lives across the call.
        let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
        if rc != 0 {
            return Err(RealtimeError::Scheduler {
                priority,
                source: std::io::Error::last_os_error(),
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_asked_is_nothing_done() {
        assert!(apply(None, &[]).is_ok());
    }

    #[test]
    fn out_of_range_values_are_named() {
        assert!(matches!(
            apply(Some(0), &[]),
            Err(RealtimeError::Priority(0))
        ));
        assert!(matches!(
            apply(Some(99), &[]),
            Err(RealtimeError::Priority(99))
        ));
        assert!(matches!(
            apply(None, &[1 << 20]),
            Err(RealtimeError::Cpu(_))
        ));
    }

    #[test]
    fn pinning_to_cpu_0_works_in_a_thread_of_its_own() {
        std::thread::spawn(|| apply(None, &[0]).map_err(|e| e.to_string()))
            .join()
            .unwrap()
            .unwrap();
    }
}
