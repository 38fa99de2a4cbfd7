//! The pipeline's iceoryx2 domain: where its files live, who may touch them, and which process
//! owns the prefix.
//!
//! - **Files.** iceoryx2 keeps node and service records and event sockets under its root path
//!   (`/tmp/iceoryx2/` unless `[pipeline] iceoryx2_root` or `ATTITUDE_IOX2_ROOT` says otherwise;
//!   `attitude run` makes a root of its own, [`run_root`], and removes it when it stops cleanly)
//!   and shared memory in `/dev/shm/iox2_PREFIX_…`. A configured root must be a directory of
//!   this user that no one else can enter (it is created 0700 when missing), as systemd's
//!   `RuntimeDirectory=` makes it. Every segment iceoryx2 makes is 0600 but one: the domain's
//!   node counter (`…global_mgmt`), which iceoryx2 creates world-writable; it is set to 0600
//!   here, and a pipeline refuses to start on one that another user owns.
//! - **A damaged counter** (overwritten, or left by another iceoryx2 version) makes iceoryx2
//!   refuse every node of the prefix. When no process of the prefix is alive it is removed and
//!   made again (the counter only orders node creation); otherwise the error names the file.
//! - **Ownership.** A service is alone on its prefix: a second fuser (say) is refused with the
//!   pid of the first. A supervisor (`run`) needs the whole prefix: it is refused while another
//!   supervisor or any service is alive on it. Each claim is an exclusive `flock` on a file of
//!   this user's (`attitude_PREFIX.pipeline.lock`, `attitude_PREFIX.service-fuser.lock`, in the
//!   configured root or `/dev/shm`, the run root's in `/dev/shm`), so of two started at the same moment exactly one wins, and
//!   the kernel releases it when its process dies, however it dies.
//! - **Dead nodes** of processes that were killed are removed at every start, with iceoryx2's
//!   own detection (`Node::list`, `NodeState::Dead`, `try_remove_stale_resources`).

use crate::config::CommonConfig;
use crate::ipc::IpcError;
use crate::messages::ProcessRole;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::{Path as StdPath, PathBuf};

/// Environment variable naming iceoryx2's root path when the configuration does not.
pub const ROOT_ENV: &str = "ATTITUDE_IOX2_ROOT";

/// Where POSIX shared memory lives on Linux.
const SHM_DIR: &str = "/dev/shm";

/// Node names (after `PREFIX-`) of supervisors: processes that start a whole pipeline.
pub const SUPERVISOR_NAMES: [&str; 2] = ["run", "launch"];

/// How a node takes its place on the prefix.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Claim {
    /// One process of this name per prefix (a service): refused while an older one is alive.
    Sole,
    /// The whole prefix (a supervisor): refused while any pipeline process older than it is
    /// alive (newer ones are its own children, or latecomers that give way themselves).
    Pipeline,
    /// Nothing: a monitor (`status`), a tool or a test.
    Nothing,
}

/// One node of the domain as iceoryx2 lists it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeEntry {
    /// The name after `PREFIX-` (`fuser`, `run`, `status`, …); empty when unreadable.
    pub name: String,
    /// The process that made it.
    pub pid: u32,
    /// Whether its process still lives.
    pub alive: bool,
    /// Creation order: iceoryx2's creation time of the node id (monotonic clock, ns), then
    /// the raw id.
    order: (u128, u128),
}

impl NodeEntry {
    /// Whether it is a process of a pipeline (a service or a supervisor), not a monitor.
    pub fn is_pipeline_process(&self) -> bool {
        is_pipeline_name(&self.name)
    }
}

fn is_pipeline_name(name: &str) -> bool {
    [
        ProcessRole::ImuReader,
        ProcessRole::Fuser,
        ProcessRole::Logger,
    ]
    .iter()
    .any(|r| r.name() == name)
        || SUPERVISOR_NAMES.contains(&name)
}

/// The root path given for this pipeline: the configuration's `iceoryx2_root`, else
/// `$ATTITUDE_IOX2_ROOT`.
pub fn configured_root(common: &CommonConfig) -> Option<PathBuf> {
    common.iceoryx2_root.clone().or_else(|| {
        std::env::var_os(ROOT_ENV)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
    })
}

/// iceoryx2's root path for this pipeline, if not iceoryx2's default: the
/// [`configured_root`], else the [`run_root`] of the prefix while it exists (a `run` is on the
/// prefix, or one was killed), so that `status` and anything else started on the prefix meet
/// the run's processes there.
pub fn root_override(common: &CommonConfig) -> Option<PathBuf> {
    configured_root(common).or_else(|| {
        let root = run_root(&common.prefix);
        std::fs::symlink_metadata(&root)
            .is_ok_and(|m| m.is_dir())
            .then_some(root)
    })
}

/// The root `attitude run` keeps the iceoryx2 files of `prefix` in when none is configured:
/// `/tmp/att-HHHHHHH`, one per user and prefix (7 hex digits of an FNV-1a hash of the user id
/// and the prefix). A one-shot run should not leave records in, or depend on, the
/// `/tmp/iceoryx2` that every iceoryx2 program of the machine shares; it is removed when the
/// run stops cleanly.
///
/// Short on purpose: iceoryx2's event sockets are `ROOT/iox2_PREFIX_<30 digits>.event`, and a
/// unix socket's path holds 107 bytes, which a 48-character prefix under a root of 16 (as
/// iceoryx2's own `/tmp/iceoryx2`, 13) still fits. Two prefixes whose hashes meet would share a
/// root as every prefix shares `/tmp/iceoryx2`: harmless, their files are named apart.
pub fn run_root(prefix: &str) -> PathBuf {
    // FNV-1a, 64 bits: stable across builds and platforms (std's hashers are not).
    let hash = effective_uid()
        .to_le_bytes()
        .into_iter()
        .chain(prefix.bytes())
        .fold(0xcbf2_9ce4_8422_2325_u64, |h, b| {
            (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
        });
    PathBuf::from(format!("/tmp/att-{:07x}", hash >> 36))
}

/// Removes the run root `root` if iceoryx2 left nothing in it but its empty `nodes/` and
/// `services/`: never another prefix's files, nor a live process's.
fn remove_if_empty(root: &StdPath) -> std::io::Result<()> {
    for dir in ["nodes", "services"] {
        let _ = std::fs::remove_dir(root.join(dir));
    }
    std::fs::remove_dir(root)
}

/// After a monitor (`status`) that looked at a `run` has dropped its node: the run root it
/// used, if the run has ended meanwhile and the monitor was the last to use it (the run keeps
/// a root in which a monitor's node still lives). Does nothing while anything is left in it.
pub fn tidy_run_root(common: &CommonConfig) {
    if configured_root(common).is_none() {
        let _ = remove_if_empty(&run_root(&common.prefix));
    }
}

/// The directory of the prefix's lock files: the configured root (not the run's own, whose
/// processes must exclude those of the default root too), else `/dev/shm`, beside the shared
/// memory that every root's processes of the prefix would share.
fn lock_dir(common: &CommonConfig) -> PathBuf {
    match configured_root(common) {
        Some(root) if root != run_root(&common.prefix) => root,
        _ => PathBuf::from(SHM_DIR),
    }
}

/// The [`run_root`] of a `run`, held for as long as it lives and removed when it is dropped,
/// unless a process of the prefix is still alive in it (a service that outlived a failed stop:
/// the next `run` on the prefix cleans it up) or it holds anything but iceoryx2's empty
/// directories (another prefix's run sharing it).
#[derive(Debug)]
pub struct RunRoot {
    common: CommonConfig,
    /// Left in place at drop: another run owns the prefix, and with it this root.
    leave: bool,
}

impl RunRoot {
    /// Makes (or takes over, after a killed run) the run root of `common.prefix`, private to
    /// this user. Refused, before anything is made, while another pipeline holds the prefix or
    /// while a process of the prefix lives in the default root: it would not see a root made
    /// under it.
    pub fn create(common: &CommonConfig) -> Result<Self, IpcError> {
        let root = run_root(&common.prefix);
        // Holding the prefix's pipeline lock for a moment: free, or someone owns the prefix.
        drop(lock(common, &lock_path(common, "pipeline"), "run")?);
        let default = crate::ipc::domain_config(&common.prefix)?;
        // Listing fails only when there is nothing to list (no default root yet).
        if let Some(other) = list_nodes(&common.prefix, &default)
            .unwrap_or_default()
            .into_iter()
            .filter(|n| n.alive && n.is_pipeline_process())
            .min_by_key(|n| n.order)
        {
            return Err(IpcError::InUse {
                prefix: common.prefix.clone(),
                holder: other.name,
                pid: other.pid,
            });
        }
        check_private_root(&root)?;
        Ok(Self {
            common: CommonConfig {
                iceoryx2_root: Some(root),
                ..common.clone()
            },
            leave: false,
        })
    }

    /// Leaves the root in place when this is dropped: for a run refused because another one,
    /// started at the same moment, took the prefix first. The root is the prefix's, so it is
    /// that run's too, and removing it would pull it from under its services as they start.
    pub fn leave_to_its_owner(&mut self) {
        self.leave = true;
    }

    /// The pipeline's configuration with the run root as its iceoryx2 root.
    pub fn common(&self) -> &CommonConfig {
        &self.common
    }
}

impl Drop for RunRoot {
    fn drop(&mut self) {
        let Some(root) = self.common.iceoryx2_root.clone().filter(|_| !self.leave) else {
            return;
        };
        // What a service stopped while it started, or killed, left behind would keep the root.
        let alive = config(&self.common)
            .and_then(|c| remove_dead_nodes(&self.common.prefix, &c))
            .map(|nodes| nodes.into_iter().filter(|n| n.alive).collect::<Vec<_>>());
        match alive {
            Ok(alive) if alive.is_empty() => {
                if let Err(e) = remove_if_empty(&root) {
                    tracing::warn!(root = %root.display(), "the run's iceoryx2 root is kept: {e}");
                }
            }
            Ok(alive) => tracing::warn!(
                root = %root.display(),
                "the run's iceoryx2 root is kept: {} still alive in it",
                alive
                    .iter()
                    .map(|n| format!("{} (pid {})", n.name, n.pid))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            Err(e) => {
                tracing::warn!(root = %root.display(), "the run's iceoryx2 root is kept: {e}")
            }
        }
    }
}

fn boxed(e: impl std::error::Error + Send + Sync + 'static) -> crate::ipc::Iceoryx2Error {
    Box::new(e)
}

/// The iceoryx2 configuration of the pipeline: its own resource prefix (so that nodes,
/// services and shared memory of two prefixes never meet) and root path.
pub fn config(common: &CommonConfig) -> Result<Config, IpcError> {
    let mut config = crate::ipc::domain_config(&common.prefix)?;
    if let Some(root) = root_override(common) {
        let text = root.to_string_lossy().into_owned();
        let path = Path::new(text.as_bytes()).map_err(|e| IpcError::BadName {
            name: text.clone(),
            source: boxed(e),
        })?;
        config.global.set_root_path(&path);
    }
    Ok(config)
}

/// What iceoryx2 would need to make this node, checked and tidied: the root path, the
/// domain's counter file, dead nodes of killed processes. Returns the nodes of the domain
/// as they were after the clean-up.
pub fn prepare(common: &CommonConfig, config: &Config) -> Result<Vec<NodeEntry>, IpcError> {
    check_root(common)?;
    if let Some(file) = counter_file(&common.prefix) {
        check_own_file(&file)?;
    }
    remove_dead_nodes(&common.prefix, config)
}

/// The configured root, if any, checked (and made 0700 when missing): every process that
/// makes a node calls it first, or iceoryx2 would make the directory with its own mode.
pub fn check_root(common: &CommonConfig) -> Result<(), IpcError> {
    match root_override(common) {
        Some(root) => check_private_root(&root),
        None => Ok(()),
    }
}

/// Creates the root directory 0700 when missing; refuses one that is not this user's or that
/// others can enter.
fn check_private_root(root: &StdPath) -> Result<(), IpcError> {
    let refuse = |why: String| IpcError::Files {
        path: root.to_owned(),
        problem: why,
    };
    if !root.is_absolute() {
        return Err(refuse("iceoryx2's root path must be absolute".to_owned()));
    }
    if !root.exists() {
        std::fs::DirBuilder::new()
            .recursive(true)
            .mode(0o700)
            .create(root)
            .map_err(|e| refuse(format!("cannot create it: {e}")))?;
    }
    let meta = std::fs::symlink_metadata(root).map_err(|e| refuse(e.to_string()))?;
    if !meta.is_dir() {
        return Err(refuse(
            "iceoryx2's root path is not a directory (a symbolic link is refused too)".to_owned(),
        ));
    }
    if meta.uid() != effective_uid() {
        return Err(refuse(format!(
            "it belongs to uid {}, not to this user (uid {}): another user could read and change the pipeline's IPC",
            meta.uid(),
            effective_uid()
        )));
    }
    let mode = meta.permissions().mode() & 0o777;
    if mode & 0o077 != 0 {
        return Err(refuse(format!(
            "its mode is {mode:04o}: other users can enter it; make it private with `chmod 700 {}`",
            root.display()
        )));
    }
    Ok(())
}

fn effective_uid() -> u32 {
    // SAFETY: geteuid(2) cannot fail.
    unsafe { libc::geteuid() }
}

/// The domain's node counter in shared memory, if it exists:
/// `/dev/shm/iox2_PREFIX_<40 hex>_node.<version>.global_mgmt`.
pub fn counter_file(prefix: &str) -> Option<PathBuf> {
    let start = format!("iox2_{prefix}_");
    let entries = std::fs::read_dir(SHM_DIR).ok()?;
    entries.flatten().map(|e| e.path()).find(|path| {
        path.file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_prefix(&start))
            .is_some_and(is_counter_file_rest)
    })
}

/// `<40 hex>_node.<a>_<b>_<c>.global_mgmt`: what follows the prefix in the counter's name
/// (checked exactly, so that prefix `a` never takes prefix `a_b`'s file).
fn is_counter_file_rest(rest: &str) -> bool {
    let Some((hash, tail)) = rest.split_once('_') else {
        return false;
    };
    hash.len() == 40
        && hash.bytes().all(|b| b.is_ascii_hexdigit())
        && tail
            .strip_prefix("node.")
            .and_then(|t| t.strip_suffix(".global_mgmt"))
            .and_then(version_of)
            .is_some()
}

/// `0_10_0` → iceoryx2's version word as its segments store it.
fn version_of(text: &str) -> Option<u64> {
    let mut parts = text.split('_').map(|p| p.parse::<u16>().ok());
    let (major, minor, patch) = (parts.next()??, parts.next()??, parts.next()??);
    if parts.next().is_some() {
        return None;
    }
    Some((u64::from(major) << 32) | (u64::from(minor) << 16) | u64::from(patch))
}

/// Refuses a counter file another user made; makes ours private.
fn check_own_file(file: &StdPath) -> Result<(), IpcError> {
    let Ok(meta) = std::fs::symlink_metadata(file) else {
        return Ok(()); // gone meanwhile
    };
    if meta.uid() != effective_uid() {
        return Err(IpcError::Files {
            path: file.to_owned(),
            problem: format!(
                "it belongs to uid {}, not to this user (uid {}): another user can read and change this prefix's shared memory; remove it as its owner or root, or choose another --prefix",
                meta.uid(),
                effective_uid()
            ),
        });
    }
    make_private(file, &meta)
}

fn make_private(file: &StdPath, meta: &std::fs::Metadata) -> Result<(), IpcError> {
    if meta.permissions().mode() & 0o077 != 0 {
        std::fs::set_permissions(file, std::fs::Permissions::from_mode(0o600)).map_err(|e| {
            IpcError::Files {
                path: file.to_owned(),
                problem: format!("cannot make it private (0600): {e}"),
            }
        })?;
    }
    Ok(())
}

/// After the node exists: iceoryx2 has just made the counter world-writable (0666) if it
/// created it; make it this user's alone.
pub fn secure_after_create(prefix: &str) -> Result<(), IpcError> {
    match counter_file(prefix) {
        Some(file) => check_own_file(&file),
        None => Ok(()),
    }
}

/// What is wrong with the counter file, if anything: its header is not the version word of
/// the iceoryx2 its name says (overwritten, or never finished).
pub fn counter_damage(file: &StdPath) -> Option<String> {
    let expected = file
        .file_name()
        .and_then(|n| n.to_str())
        .and_then(|n| n.strip_suffix(".global_mgmt"))
        .and_then(|n| n.rsplit_once("_node.").map(|(_, v)| v))
        .and_then(version_of)?;
    let bytes = match std::fs::read(file) {
        Ok(b) => b,
        Err(e) => return Some(format!("it cannot be read: {e}")),
    };
    let Some(head) = bytes.get(..8) else {
        return Some(format!("it is {} bytes long, too short", bytes.len()));
    };
    let mut word = [0u8; 8];
    word.copy_from_slice(head);
    let found = u64::from_ne_bytes(word);
    (found != expected).then(|| {
        format!("its header is {found:#018x} where iceoryx2 writes {expected:#018x} (overwritten, or made by another iceoryx2 version)")
    })
}

/// The nodes of the domain (alive and dead), as iceoryx2 lists them.
pub fn list_nodes(prefix: &str, config: &Config) -> Result<Vec<NodeEntry>, IpcError> {
    let mut nodes = Vec::new();
    let name_start = format!("{prefix}-");
    Node::<ipc::Service>::list(config, |state| {
        let (view_id, details, alive) = match &state {
            NodeState::Alive(v) => (*v.id(), v.details().clone(), true),
            NodeState::Dead(v) => (*v.id(), v.details().clone(), false),
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => {
                return CallbackProgression::Continue
            }
        };
        let name = details
            .as_ref()
            .map(|d| d.name().as_str().to_owned())
            .unwrap_or_default();
        let pid = details
            .as_ref()
            .map(|d| d.process_id().value())
            .or_else(|| view_id.pid::<ipc::Service>().ok().map(|p| p.value()))
            .unwrap_or(0);
        let created = view_id
            .creation_time::<ipc::Service>()
            .map(|t| u128::from(t.seconds()) * 1_000_000_000 + u128::from(t.nanoseconds()))
            .unwrap_or(0);
        nodes.push(NodeEntry {
            name: name.strip_prefix(&name_start).unwrap_or(&name).to_owned(),
            pid: u32::try_from(pid).unwrap_or(0),
            alive,
            order: (created, view_id.value()),
        });
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::Node {
        name: format!("{prefix} (listing its nodes)"),
        source: boxed(e),
    })?;
    Ok(nodes)
}

/// Removes the resources of every dead node of the domain (processes killed without a chance
/// to clean up); returns the nodes left.
fn remove_dead_nodes(prefix: &str, config: &Config) -> Result<Vec<NodeEntry>, IpcError> {
    let mut removed = Vec::new();
    let name_start = format!("{prefix}-");
    let listed = Node::<ipc::Service>::list(config, |state| {
        if let NodeState::Dead(view) = state {
            let label = view
                .details()
                .as_ref()
                .map(|d| {
                    let name = d.name().as_str();
                    format!(
                        "{} (pid {})",
                        name.strip_prefix(&name_start).unwrap_or(name),
                        d.process_id().value()
                    )
                })
                .unwrap_or_else(|| "a node".to_owned());
            match view.try_remove_stale_resources() {
                Ok(()) => removed.push(label),
                Err(e) => tracing::warn!("cannot remove the dead node {label}: {e:?}"),
            }
        }
        CallbackProgression::Continue
    });
    if let Err(e) = listed {
        tracing::warn!("cannot list the nodes of prefix {prefix:?}: {e:?}");
    }
    if !removed.is_empty() {
        tracing::info!(
            prefix,
            "removed what killed processes left behind: {}",
            removed.join(", ")
        );
    }
    list_nodes(prefix, config)
}

/// A claim on the prefix, held for as long as it lives (the process's lifetime): an exclusive
/// `flock` on a file of this user's, which the kernel releases when the process ends, however
/// it ends.
#[derive(Debug)]
pub struct ClaimGuard {
    _file: std::fs::File,
}

/// The lock file of `what` (`pipeline`, `service-fuser`, …): in the [`lock_dir`].
fn lock_path(common: &CommonConfig, what: &str) -> PathBuf {
    lock_dir(common).join(format!("attitude_{}.{what}.lock", common.prefix))
}

/// Takes `claim` for the node `name`, refusing (with the process in the way) when another
/// process holds it. Two processes that try at the same moment cannot both get it.
pub fn claim(
    common: &CommonConfig,
    config: &Config,
    name: &str,
    claim: Claim,
) -> Result<Option<ClaimGuard>, IpcError> {
    let (what, holder) = match claim {
        Claim::Nothing => return Ok(None),
        Claim::Sole => (format!("service-{name}"), name),
        Claim::Pipeline => ("pipeline".to_owned(), name),
    };
    let guard = lock(common, &lock_path(common, &what), holder)?;
    if claim == Claim::Pipeline {
        // A service started by hand (or left over by a killed supervisor) also owns the prefix.
        let me = std::process::id();
        let in_the_way = list_nodes(&common.prefix, config)?
            .into_iter()
            .filter(|n| n.alive && n.pid != me && n.is_pipeline_process())
            .min_by_key(|n| (!SUPERVISOR_NAMES.contains(&n.name.as_str()), n.order));
        if let Some(other) = in_the_way {
            return Err(IpcError::InUse {
                prefix: common.prefix.clone(),
                holder: other.name,
                pid: other.pid,
            });
        }
    }
    Ok(Some(guard))
}

fn lock(common: &CommonConfig, path: &StdPath, holder: &str) -> Result<ClaimGuard, IpcError> {
    use std::io::{Read, Seek, Write};
    use std::os::fd::AsRawFd;
    use std::os::unix::fs::OpenOptionsExt;
    let fail = |problem: String| IpcError::Files {
        path: path.to_owned(),
        problem,
    };
    let mut file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .mode(0o600)
        .custom_flags(libc::O_NOFOLLOW)
        .open(path)
        .map_err(|e| fail(format!("cannot open the prefix's lock file: {e}")))?;
    let meta = file.metadata().map_err(|e| fail(e.to_string()))?;
    if meta.uid() != effective_uid() || !meta.is_file() {
        return Err(fail(format!(
            "it belongs to uid {}, not to this user (uid {}): another user has taken this prefix's name; remove it as its owner or root, or choose another --prefix",
            meta.uid(),
            effective_uid()
        )));
    }
    // SAFETY: flock(2) on a descriptor we own.
    if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
        let err = std::io::Error::last_os_error();
        if err.raw_os_error() != Some(libc::EWOULDBLOCK) {
            return Err(fail(format!("cannot lock it: {err}")));
        }
        // The holder writes its pid right after it locks: give it a moment.
        let mut pid = 0;
        for _ in 0..50 {
            let mut text = String::new();
            let _ = file.rewind();
            let _ = file.read_to_string(&mut text);
            if let Ok(p) = text.trim().parse() {
                pid = p;
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
        return Err(IpcError::InUse {
            prefix: common.prefix.clone(),
            holder: holder.to_owned(),
            pid,
        });
    }
    // A supervisor that stopped cleanly removes its prefix's lock files (see
    // [`remove_leftovers`]): a lock taken on a file that was removed meanwhile guards nothing,
    // so take the one now at the path.
    let here = std::fs::symlink_metadata(path).map(|m| (m.dev(), m.ino()));
    if here.ok() != Some((meta.dev(), meta.ino())) {
        drop(file);
        return lock(common, path, holder);
    }
    file.set_len(0)
        .and_then(|()| file.rewind())
        .and_then(|()| write!(file, "{}", std::process::id()))
        .map_err(|e| fail(format!("cannot write this process's pid into it: {e}")))?;
    Ok(ClaimGuard { _file: file })
}

/// After a clean stop of a supervisor (`run`, `launch`) whose processes have all exited: removes
/// what the prefix left in shared memory and in its lock directory (the lock files of the
/// supervisor and its services, the domain's node counter), unless a process of the prefix
/// still lives. The supervisor still holds the prefix's claim while it does this, so no
/// other pipeline is starting on it. Returns the files removed.
pub fn remove_leftovers(common: &CommonConfig, config: &Config) -> Result<usize, IpcError> {
    let me = std::process::id();
    if list_nodes(&common.prefix, config)?
        .iter()
        .any(|n| n.alive && n.pid != me)
    {
        return Ok(0);
    }
    let dir = lock_dir(common);
    let locks = format!("attitude_{}.", common.prefix);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map(|entries| {
            entries
                .flatten()
                .map(|e| e.path())
                .filter(|p| {
                    p.file_name()
                        .and_then(|n| n.to_str())
                        .and_then(|n| n.strip_prefix(&locks))
                        .is_some_and(|rest| rest.ends_with(".lock") && !rest.contains('/'))
                })
                .collect()
        })
        .unwrap_or_default();
    files.extend(counter_file(&common.prefix));
    let mut removed = 0;
    for file in files {
        if std::fs::symlink_metadata(&file).is_ok_and(|m| m.uid() == effective_uid())
            && std::fs::remove_file(&file).is_ok()
        {
            removed += 1;
        }
    }
    Ok(removed)
}

/// Node creation failed: if the domain's counter file is damaged, remove it when no process of
/// the prefix is alive (the caller retries) and say so; otherwise explain which file is wrong.
pub fn diagnose_creation_failure(prefix: &str, config: &Config) -> Result<bool, IpcError> {
    let Some(file) = counter_file(prefix) else {
        return Ok(false);
    };
    let Some(damage) = counter_damage(&file) else {
        return Ok(false);
    };
    let alive: Vec<String> = list_nodes(prefix, config)
        .unwrap_or_default()
        .into_iter()
        .filter(|n| n.alive)
        .map(|n| format!("{} (pid {})", n.name, n.pid))
        .collect();
    if !alive.is_empty() {
        return Err(IpcError::Files {
            path: file,
            problem: format!(
                "{damage}; it cannot be replaced while {} use(s) the prefix: stop them, then start again",
                alive.join(", ")
            ),
        });
    }
    std::fs::remove_file(&file).map_err(|e| IpcError::Files {
        path: file.clone(),
        problem: format!("{damage}; removing it failed: {e}"),
    })?;
    tracing::warn!(
        file = %file.display(),
        "iceoryx2's node counter of prefix {prefix:?} was damaged ({damage}); no process used it, so it was removed and is made again"
    );
    Ok(true)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_counter_file_of_a_prefix_is_told_from_a_longer_prefix_s() {
        let hash = "9204dd183d1c4d8e1ff592a30766ffa6765aa8b5";
        assert!(is_counter_file_rest(&format!(
            "{hash}_node.0_10_0.global_mgmt"
        )));
        // prefix "a" must not take the file of prefix "a_b"
        assert!(!is_counter_file_rest(&format!(
            "b_{hash}_node.0_10_0.global_mgmt"
        )));
        assert!(!is_counter_file_rest(&format!(
            "{hash}_node.0_10_0.dynamic"
        )));
    }

    #[test]
    fn the_version_word_is_the_one_iceoryx2_stores() {
        assert_eq!(version_of("0_10_0"), Some(10 << 16));
        assert_eq!(version_of("1_2_3"), Some((1 << 32) | (2 << 16) | 3));
        assert_eq!(version_of("1_2"), None);
        assert_eq!(version_of("1_2_3_4"), None);
    }

    #[test]
    fn a_counter_file_filled_with_ff_is_found_damaged_and_a_good_one_is_not() {
        let dir = tempfile_dir();
        let name = "iox2_x_9204dd183d1c4d8e1ff592a30766ffa6765aa8b5_node.0_10_0.global_mgmt";
        let path = dir.join(name);
        let mut good = (10u64 << 16).to_ne_bytes().to_vec();
        good.extend([0u8; 8]);
        std::fs::write(&path, &good).unwrap();
        assert_eq!(counter_damage(&path), None);
        std::fs::write(&path, [0xFFu8; 16]).unwrap();
        assert!(counter_damage(&path)
            .unwrap()
            .contains("0xffffffffffffffff"));
        std::fs::write(&path, [0u8; 3]).unwrap();
        assert!(counter_damage(&path).unwrap().contains("too short"));
        let _ = std::fs::remove_dir_all(dir);
    }

    fn tempfile_dir() -> PathBuf {
        let dir = std::env::temp_dir().join(format!("attitude-domain-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn a_claim_held_is_refused_to_the_next_with_the_holder_s_pid_and_free_once_dropped() {
        let common = CommonConfig {
            prefix: format!("claimtest{}", std::process::id()),
            ..CommonConfig::default()
        };
        let config = config(&common).unwrap();
        let first = claim(&common, &config, "fuser", Claim::Sole).unwrap();
        assert!(first.is_some());
        match claim(&common, &config, "fuser", Claim::Sole) {
            Err(IpcError::InUse { holder, pid, .. }) => {
                assert_eq!((holder.as_str(), pid), ("fuser", std::process::id()));
            }
            other => panic!("a second fuser was not refused: {other:?}"),
        }
        // Another name is another claim.
        assert!(claim(&common, &config, "logger", Claim::Sole).is_ok());
        drop(first);
        assert!(claim(&common, &config, "fuser", Claim::Sole).is_ok());
        let path = lock_path(&common, "service-fuser");
        let mode = std::fs::metadata(&path).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600);
        for what in ["service-fuser", "service-logger"] {
            let _ = std::fs::remove_file(lock_path(&common, what));
        }
    }

    #[test]
    fn only_services_and_supervisors_are_pipeline_processes() {
        for name in ["imu-reader", "fuser", "logger", "run", "launch"] {
            assert!(is_pipeline_name(name), "{name}");
        }
        for name in ["status", "testpub", ""] {
            assert!(!is_pipeline_name(name), "{name}");
        }
    }
}
