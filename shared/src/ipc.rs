//! The pipeline's iceoryx2 services, opened one way everywhere with explicit QoS.
//!
//! Every topic is a publish-subscribe service paired with an event service of the same name:
//! a publisher notifies after each send, so a consumer sleeps in a WaitSet until data arrives
//! instead of polling. iceoryx2's defaults (2 samples per subscriber, silent overwrite) would lose
//! data under any hiccup, so every queue here holds at least two seconds at 2 kHz, and loss is
//! counted by `seq` at the consumer.
//!
//! ```no_run
//! use shared::ipc::{Pipeline, Topic};
//! use shared::{CommonConfig, ImuSample, ProcessRole};
//! let pipeline = Pipeline::open(ProcessRole::ImuReader, &CommonConfig::default())?;
//! let out = pipeline.publisher::<ImuSample>(Topic::Imu)?;
//! out.publish(ImuSample::default())?;
//! # Ok::<(), shared::ipc::IpcError>(())
//! ```

use crate::config::{CommonConfig, FlowMode};
use crate::domain::{self, Claim};
use crate::messages::ProcessRole;
use iceoryx2::node::NodeWaitFailure;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use iceoryx2::waitset::{WaitSetAttachmentId, WaitSetGuard, WaitSetRunResult};
use std::cell::Cell;
use std::fmt::Debug;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The topics of the pipeline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Topic {
    /// `ImuSample`s from the imu-reader.
    Imu,
    /// `Attitude`s from the fuser.
    Attitude,
    /// `Health` reports from every process.
    Health,
    /// `SessionInfo` of every process, kept as history for late subscribers.
    Session,
}

impl Topic {
    /// The service name under `prefix`.
    pub fn service_name(self, prefix: &str) -> String {
        let leaf = match self {
            Topic::Imu => "imu/sample",
            Topic::Attitude => "attitude",
            Topic::Health => "health",
            Topic::Session => "session",
        };
        format!("{prefix}/{leaf}")
    }

    /// Queue depth of each subscriber: two seconds at 2 kHz for data, a minute of reports for
    /// health.
    pub fn buffer_size(self) -> usize {
        match self {
            Topic::Imu | Topic::Attitude => 4096,
            Topic::Health => 64,
            Topic::Session => 8,
        }
    }

    /// Samples a late subscriber receives on connecting.
    fn history(self) -> usize {
        match self {
            Topic::Session => 4,
            _ => 0,
        }
    }

    /// How many processes may publish: a reader (or a replaying reader and a live one during a
    /// hand-over), one fuser, every process's health.
    fn max_publishers(self) -> usize {
        match self {
            Topic::Imu | Topic::Attitude => 2,
            Topic::Health | Topic::Session => 8,
        }
    }
}

/// Subscribers and publishers per service (fuser, logger, a flight controller, monitors, `run`).
const MAX_SUBSCRIBERS: usize = 8;
const MAX_NODES: usize = 16;
/// How long a process waits for another to finish creating a service it wants to open.
pub const SERVICE_CREATION_TIMEOUT: Duration = Duration::from_secs(15);

/// In as-fast-as-possible mode, a subscriber whose queue stays full this long is deemed dead:
/// this sample is not delivered to it, and while its queue stays full later samples are not
/// either (without waiting again), so a crashed consumer cannot hang its producer. Every such
/// delivery is counted.
const STALLED_SUBSCRIBER_TIMEOUT: Duration = Duration::from_secs(10);

/// An error as iceoryx2 (or this layer) reported it, kept with its type: a caller can
/// `downcast_ref` it to, say, `PublisherCreateError` and match on the variant.
pub type Iceoryx2Error = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Errors of the IPC layer, each naming the service or node concerned, with iceoryx2's error
/// as the source.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// A name was not accepted (by iceoryx2, or the prefix by the pipeline's rules).
    #[error("invalid iceoryx2 name {name:?}: {source}")]
    BadName {
        /// The name.
        name: String,
        /// Why.
        #[source]
        source: Iceoryx2Error,
    },
    /// The node could not be created.
    #[error("cannot create iceoryx2 node {name:?}: {source}")]
    Node {
        /// The node name.
        name: String,
        /// iceoryx2's error.
        #[source]
        source: Iceoryx2Error,
    },
    /// A service could not be opened or created.
    #[error("cannot open service {service:?}: {source}{hint}")]
    Service {
        /// The service name.
        service: String,
        /// iceoryx2's error.
        #[source]
        source: Iceoryx2Error,
        /// What to check.
        hint: &'static str,
    },
    /// A port (publisher, subscriber, notifier, listener) could not be created.
    #[error("cannot create {port} on {service:?}: {source}")]
    Port {
        /// Which kind of port.
        port: &'static str,
        /// The service name.
        service: String,
        /// iceoryx2's error.
        #[source]
        source: Iceoryx2Error,
    },
    /// Sending or receiving failed.
    #[error("{op} on {service:?} failed: {source}")]
    Transfer {
        /// What was attempted.
        op: &'static str,
        /// The service name.
        service: String,
        /// iceoryx2's error.
        #[source]
        source: Iceoryx2Error,
    },
    /// The WaitSet could not be created, attached to or run.
    #[error("waitset ({what}): {source}")]
    WaitSet {
        /// What was attempted.
        what: &'static str,
        /// iceoryx2's error.
        #[source]
        source: Iceoryx2Error,
    },
    /// Waiting for subscribers timed out.
    #[error("no {wanted} subscriber(s) on {service:?} after {waited:?} (found {found})")]
    NoSubscribers {
        /// The service name.
        service: String,
        /// How many were awaited.
        wanted: usize,
        /// How many there were.
        found: usize,
        /// How long it waited.
        waited: Duration,
    },
    /// A termination signal arrived while waiting.
    #[error("interrupted by a termination signal")]
    Interrupted,
    /// Another process owns the prefix (or this service's place on it).
    #[error("prefix {prefix:?} is in use: {holder} (pid {pid}) is running on it; stop it first, or choose another --prefix")]
    InUse {
        /// The prefix.
        prefix: String,
        /// The name of the process in the way (`fuser`, `run`, …).
        holder: String,
        /// Its pid.
        pid: u32,
    },
    /// One of iceoryx2's files is not safe or not sound to use.
    #[error("iceoryx2's file {}: {problem}", path.display())]
    Files {
        /// The file or directory.
        path: std::path::PathBuf,
        /// What is wrong and what to do.
        problem: String,
    },
}

impl crate::exit::ExitStatus for IpcError {
    fn exit_code(&self) -> Option<u8> {
        Some(crate::exit::IPC)
    }
}

impl IpcError {
    /// A WaitSet error: `source` is what failed (an iceoryx2 error, or a message).
    pub fn waitset(what: &'static str, source: impl Into<Iceoryx2Error>) -> Self {
        Self::WaitSet {
            what,
            source: source.into(),
        }
    }
}

fn boxed(e: impl std::error::Error + Send + Sync + 'static) -> Iceoryx2Error {
    Box::new(e)
}

/// The node of one process, in the pipeline's namespace.
pub struct Pipeline {
    node: Node<ipc::Service>,
    prefix: String,
    flow: FlowMode,
    /// This process's claim on the prefix, released when it ends.
    _claim: Option<domain::ClaimGuard>,
}

impl Pipeline {
    /// Creates this process's node in the domain of `common.prefix`; refused while another
    /// process of this role runs on the prefix.
    pub fn open(role: ProcessRole, common: &CommonConfig) -> Result<Self, IpcError> {
        Self::open_claiming(role.name(), Claim::Sole, common)
    }

    /// As [`Pipeline::open`] for a supervisor (`run`): refused while any process of a pipeline
    /// runs on the prefix.
    pub fn open_supervisor(node_name: &str, common: &CommonConfig) -> Result<Self, IpcError> {
        Self::open_claiming(node_name, Claim::Pipeline, common)
    }

    /// As [`Pipeline::open`] with a free node name that claims nothing (for monitors, tools and
    /// tests).
    pub fn open_named(node_name: &str, common: &CommonConfig) -> Result<Self, IpcError> {
        Self::open_claiming(node_name, Claim::Nothing, common)
    }

    /// Creates the node `PREFIX-node_name` after checking and tidying the domain (see
    /// [`crate::domain`]), then checks `claim`.
    pub fn open_claiming(
        node_name: &str,
        claim: Claim,
        common: &CommonConfig,
    ) -> Result<Self, IpcError> {
        common.validate().map_err(|e| IpcError::BadName {
            name: common.prefix.clone(),
            source: boxed(e),
        })?;
        let config = domain::config(common)?;
        domain::prepare(common, &config)?;
        let claim = domain::claim(common, &config, node_name, claim)?;
        let node = make_node(node_name, &config, common)?;
        // iceoryx2 installs its SIGINT/SIGTERM handler on the first termination check, not when
        // the node is made. Until then SIGTERM kills the process, and one killed while creating
        // a service leaves it "hanging in creation" for every later process of this prefix
        // (seen when `run` stops services right after a failed start). Check once now.
        if stop_requested(&node, Duration::ZERO) {
            return Err(IpcError::Interrupted);
        }
        Ok(Self {
            node,
            prefix: common.prefix.clone(),
            flow: common.flow,
            _claim: claim,
        })
    }

    /// A node that only watches (`status`): it claims nothing, and it leaves dead nodes where
    /// they are, so that they can be reported (iceoryx2 would remove them when it makes the
    /// node, opens a service, or drops the node).
    pub fn open_monitor(node_name: &str, common: &CommonConfig) -> Result<Self, IpcError> {
        common.validate().map_err(|e| IpcError::BadName {
            name: common.prefix.clone(),
            source: boxed(e),
        })?;
        domain::check_root(common)?;
        let mut config = domain::config(common)?;
        config.global.node.cleanup_dead_nodes_on_creation = false;
        config.global.node.cleanup_dead_nodes_on_destruction = false;
        config.global.service.cleanup_dead_nodes_on_open = false;
        let node = make_node(node_name, &config, common)?;
        Ok(Self {
            node,
            prefix: common.prefix.clone(),
            flow: common.flow,
            _claim: None,
        })
    }

    /// The iceoryx2 node.
    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// The namespace.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// The flow mode every service is opened with.
    pub fn flow(&self) -> FlowMode {
        self.flow
    }

    fn pubsub<T>(
        &self,
        topic: Topic,
    ) -> Result<(String, PubSubFactory<ipc::Service, T, ()>), IpcError>
    where
        T: ZeroCopySend + Debug + Copy + 'static,
    {
        let name = topic.service_name(&self.prefix);
        let service_name = service_name(&name)?;
        let factory = self
            .node
            .service_builder(&service_name)
            .publish_subscribe::<T>()
            .subscriber_max_buffer_size(topic.buffer_size())
            .subscriber_max_borrowed_samples(2)
            .history_size(topic.history())
            .enable_safe_overflow(self.flow == FlowMode::Live)
            .max_publishers(topic.max_publishers())
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|e| IpcError::Service {
                service: name.clone(),
                hint: if matches!(
                    e,
                    PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                        PublishSubscribeOpenError::IncompatibleOverflowBehavior
                    )
                ) {
                    " (the service exists with the other flow mode: every process of one pipeline needs the same `flow`)"
                } else {
                    ""
                },
                source: boxed(e),
            })?;
        Ok((name, factory))
    }

    fn event(&self, name: &str) -> Result<EventFactory<ipc::Service>, IpcError> {
        self.node
            .service_builder(&service_name(name)?)
            .event()
            .max_notifiers(MAX_SUBSCRIBERS)
            .max_listeners(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|e| IpcError::Service {
                service: name.to_owned(),
                source: boxed(e),
                hint: "",
            })
    }

    /// A publisher on `topic` that wakes the topic's listeners after every send.
    pub fn publisher<T>(&self, topic: Topic) -> Result<Outbox<T>, IpcError>
    where
        T: ZeroCopySend + Debug + Copy + 'static,
    {
        let (name, factory) = self.pubsub::<T>(topic)?;
        let events = self.event(&name)?;
        let stalled = Arc::new(AtomicU64::new(0));
        let stalled_in_handler = Arc::clone(&stalled);
        let stalled_ports: std::sync::Mutex<Vec<u128>> = std::sync::Mutex::new(Vec::new());
        let service_for_log = name.clone();
        let strategy = match self.flow {
            FlowMode::Live => BackpressureStrategy::DiscardData,
            FlowMode::AsFastAsPossible => BackpressureStrategy::RetryUntilDelivered,
        };
        let publisher = factory
            .publisher_builder()
            .max_loaned_samples(2)
            .backpressure_strategy(strategy)
            .set_backpressure_handler(move |info: &BackpressureInfo| {
                let mut stalled_ports = match stalled_ports.lock() {
                    Ok(g) => g,
                    Err(poisoned) => poisoned.into_inner(),
                };
                let known = stalled_ports.contains(&info.receiver_port_id);
                if known || info.elapsed_time > STALLED_SUBSCRIBER_TIMEOUT {
                    if !known {
                        tracing::warn!(
                            service = service_for_log,
                            "a subscriber took nothing for {:?}: skipping it while its queue is full",
                            info.elapsed_time
                        );
                        stalled_ports.push(info.receiver_port_id);
                    }
                    stalled_in_handler.fetch_add(1, Ordering::Relaxed);
                    BackpressureAction::DiscardData
                } else {
                    // `Retry` (not "follow the strategy", which would retry forever without
                    // asking again) so that the timeout above is checked on every retry.
                    BackpressureAction::Retry
                }
            })
            .create()
            .map_err(|e| IpcError::Port {
                port: "publisher",
                service: name.clone(),
                source: boxed(e),
            })?;
        let notifier = events
            .notifier_builder()
            .create()
            .map_err(|e| IpcError::Port {
                port: "notifier",
                service: name.clone(),
                source: boxed(e),
            })?;
        Ok(Outbox {
            name,
            factory,
            _events: events,
            publisher,
            notifier,
            stalled,
            waits: self.flow == FlowMode::AsFastAsPossible,
        })
    }

    /// A subscriber on `topic` with a listener to wait on: woken by every publish.
    pub fn subscriber<T>(&self, topic: Topic) -> Result<Inbox<T>, IpcError>
    where
        T: ZeroCopySend + Debug + Copy + 'static,
    {
        self.inbox(topic, true)
    }

    /// A subscriber on `topic` without a listener, for a consumer that drains on its own clock
    /// (the logger in live mode): publishers then wake nobody for it, which saves a syscall per
    /// message on their side and a wake-up per message on the consumer's.
    pub fn polled_subscriber<T>(&self, topic: Topic) -> Result<Inbox<T>, IpcError>
    where
        T: ZeroCopySend + Debug + Copy + 'static,
    {
        self.inbox(topic, false)
    }

    fn inbox<T>(&self, topic: Topic, woken: bool) -> Result<Inbox<T>, IpcError>
    where
        T: ZeroCopySend + Debug + Copy + 'static,
    {
        let (name, factory) = self.pubsub::<T>(topic)?;
        let events = self.event(&name)?;
        let subscriber = factory
            .subscriber_builder()
            .buffer_size(topic.buffer_size())
            .history_request(topic.history())
            .create()
            .map_err(|e| IpcError::Port {
                port: "subscriber",
                service: name.clone(),
                source: boxed(e),
            })?;
        let listener = if woken {
            Some(
                events
                    .listener_builder()
                    .create()
                    .map_err(|e| IpcError::Port {
                        port: "listener",
                        service: name.clone(),
                        source: boxed(e),
                    })?,
            )
        } else {
            None
        };
        Ok(Inbox {
            name,
            _factory: factory,
            _events: Some(events),
            subscriber,
            listener,
            deepest: Cell::new(0),
        })
    }

    /// A polled subscriber on `topic` if the service exists, never creating it: for a monitor
    /// (`status`) that must not make a service with settings the pipeline would then find
    /// wrong (its flow mode, say). `None` while no process of the pipeline has made it.
    pub fn existing_subscriber<T>(&self, topic: Topic) -> Result<Option<Inbox<T>>, IpcError>
    where
        T: ZeroCopySend + Debug + Copy + 'static,
    {
        use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError as E;
        let name = topic.service_name(&self.prefix);
        let factory = match self
            .node
            .service_builder(&service_name(&name)?)
            .publish_subscribe::<T>()
            .open()
        {
            Ok(f) => f,
            Err(E::DoesNotExist) => return Ok(None),
            Err(e) => {
                return Err(IpcError::Service {
                    service: name,
                    source: boxed(e),
                    hint: "",
                })
            }
        };
        let subscriber = factory
            .subscriber_builder()
            .buffer_size(topic.buffer_size())
            .create()
            .map_err(|e| IpcError::Port {
                port: "subscriber",
                service: name.clone(),
                source: boxed(e),
            })?;
        Ok(Some(Inbox {
            name,
            _factory: factory,
            _events: None,
            subscriber,
            listener: None,
            deepest: Cell::new(0),
        }))
    }

    /// Waits, with the node's signal handling, until `done()` holds; checks every millisecond.
    /// For start-up ordering only, never on a data path.
    pub fn wait_until(
        &self,
        timeout: Duration,
        mut done: impl FnMut() -> bool,
    ) -> Result<bool, IpcError> {
        let start = Instant::now();
        while !done() {
            if start.elapsed() >= timeout {
                return Ok(false);
            }
            if stop_requested(&self.node, Duration::from_millis(1)) {
                return Err(IpcError::Interrupted);
            }
        }
        Ok(true)
    }
}

/// Creates the node `PREFIX-node_name` with `config`, replacing a damaged node counter first
/// when no one uses it (see [`domain::diagnose_creation_failure`]), and makes the counter
/// private.
fn make_node(
    node_name: &str,
    config: &Config,
    common: &CommonConfig,
) -> Result<Node<ipc::Service>, IpcError> {
    let name = format!("{}-{}", common.prefix, node_name);
    let iox_name: NodeName = name.as_str().try_into().map_err(|e| IpcError::BadName {
        name: name.clone(),
        source: boxed(e),
    })?;
    let create = || {
        NodeBuilder::new()
            .name(&iox_name)
            .config(config)
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .create::<ipc::Service>()
    };
    let node = match create() {
        Ok(node) => node,
        // A damaged node counter fails every node of the prefix: replaced when no one uses it,
        // then one more try.
        Err(e) => match domain::diagnose_creation_failure(&common.prefix, config)? {
            true => create(),
            false => Err(e),
        }
        .map_err(|e| IpcError::Node {
            name: name.clone(),
            source: boxed(e),
        })?,
    };
    domain::secure_after_create(&common.prefix)?;
    Ok(node)
}

/// The iceoryx2 configuration of the domain `prefix`: its own resource prefix, so that nodes,
/// services and shared memory of two pipelines never meet.
pub fn domain_config(prefix: &str) -> Result<Config, IpcError> {
    let mut config = Config::default();
    let resource = format!("iox2_{prefix}_");
    config.global.prefix = FileName::new(resource.as_bytes()).map_err(|e| IpcError::BadName {
        name: resource.clone(),
        source: boxed(e),
    })?;
    // Services are created by whichever process comes first while the others wait for it to
    // finish. iceoryx2 waits 1 s by default; a loaded machine with a busy disk (creation
    // writes and syncs files) can take longer, and the waiting process then fails with
    // HangsInCreation although nothing is wrong.
    config.global.creation_timeout = SERVICE_CREATION_TIMEOUT;
    Ok(config)
}

fn service_name(name: &str) -> Result<ServiceName, IpcError> {
    name.try_into().map_err(|e| IpcError::BadName {
        name: name.to_owned(),
        source: boxed(e),
    })
}

/// A publisher plus the notifier that wakes its consumers.
pub struct Outbox<T: ZeroCopySend + Debug + Copy + 'static> {
    name: String,
    factory: PubSubFactory<ipc::Service, T, ()>,
    _events: EventFactory<ipc::Service>,
    publisher: Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    stalled: Arc<AtomicU64>,
    /// Whether a send may wait for a full subscriber queue (as-fast-as-possible flow).
    waits: bool,
}

/// Signals held back for as long as it lives: a send that waits for a full queue sleeps in
/// iceoryx2's adaptive wait, which gives up with `InternalError` when a signal (the SIGTERM that
/// asks the process to stop, a harmless SIGCONT) interrupts that sleep, leaving the sample
/// delivered to only some subscribers. Held back, the signal arrives right after the send.
struct SignalsHeld {
    previous: libc::sigset_t,
}

impl SignalsHeld {
    fn new() -> Self {
        // SAFETY: plain libc calls on stack-owned sigsets; pthread_sigmask only changes this
        // thread's mask and cannot fail with valid arguments.
        unsafe {
            let mut all: libc::sigset_t = std::mem::zeroed();
            let mut previous: libc::sigset_t = std::mem::zeroed();
            libc::sigfillset(&mut all);
            libc::pthread_sigmask(libc::SIG_BLOCK, &all, &mut previous);
            Self { previous }
        }
    }
}

impl Drop for SignalsHeld {
    fn drop(&mut self) {
        // SAFETY: restores the mask saved in `new`.
        unsafe {
            libc::pthread_sigmask(libc::SIG_SETMASK, &self.previous, std::ptr::null_mut());
        }
    }
}

impl<T: ZeroCopySend + Debug + Copy + 'static> Outbox<T> {
    /// Sends `value` to every subscriber and wakes them. Returns how many subscribers it reached.
    pub fn publish(&self, value: T) -> Result<usize, IpcError> {
        let held = self.waits.then(SignalsHeld::new);
        let sent = self.publisher.send_copy(value);
        drop(held);
        let delivered = sent.map_err(|e| IpcError::Transfer {
            op: "send",
            service: self.name.clone(),
            source: boxed(e),
        })?;
        self.notify()?;
        Ok(delivered)
    }

    /// Sends every value of `values` in order and wakes the subscribers once: a burst of
    /// samples (a replay at full speed) costs one wake-up instead of one per sample. Returns
    /// the subscribers the last one reached.
    pub fn publish_all(&self, values: &[T]) -> Result<usize, IpcError> {
        if values.is_empty() {
            return Ok(0);
        }
        let held = self.waits.then(SignalsHeld::new);
        let mut delivered = 0;
        for value in values {
            delivered = self
                .publisher
                .send_copy(*value)
                .map_err(|e| IpcError::Transfer {
                    op: "send",
                    service: self.name.clone(),
                    source: boxed(e),
                })?;
        }
        drop(held);
        self.notify()?;
        Ok(delivered)
    }

    /// Wakes the listeners without sending (e.g. after a batch).
    pub fn notify(&self) -> Result<(), IpcError> {
        self.notifier
            .notify()
            .map(|_| ())
            .map_err(|e| IpcError::Transfer {
                op: "notify",
                service: self.name.clone(),
                source: boxed(e),
            })
    }

    /// Connects subscribers that appeared since the last send and hands them the history (the
    /// session topic): call it now and then on a publisher that sends rarely.
    pub fn update_connections(&self) -> Result<(), IpcError> {
        use iceoryx2::port::update_connections::UpdateConnections;
        self.publisher
            .update_connections()
            .map_err(|e| IpcError::Transfer {
                op: "update connections",
                service: self.name.clone(),
                source: boxed(e),
            })
    }

    /// Subscribers connected now.
    pub fn subscribers(&self) -> usize {
        self.factory.dynamic_config().number_of_subscribers()
    }

    /// Deliveries given up because a subscriber stalled for more than 3 s (as fast as possible).
    pub fn stalled_deliveries(&self) -> u64 {
        self.stalled.load(Ordering::Relaxed)
    }

    /// The service name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Waits until at least `n` subscribers are connected, so a start-up sends nothing into the
    /// void.
    pub fn wait_for_subscribers(
        &self,
        pipeline: &Pipeline,
        n: usize,
        timeout: Duration,
    ) -> Result<(), IpcError> {
        if pipeline.wait_until(timeout, || self.subscribers() >= n)? {
            self.update_connections()
        } else {
            Err(IpcError::NoSubscribers {
                service: self.name.clone(),
                wanted: n,
                found: self.subscribers(),
                waited: timeout,
            })
        }
    }

    /// [`Outbox::wait_for_subscribers`], with a warning instead of the error once `timeout` has
    /// passed: what a service's `wait_timeout_s` promises ("the service starts anyway
    /// afterwards"). A stop requested meanwhile, or an IPC failure, is still an error.
    pub fn wait_for_subscribers_or_start(
        &self,
        pipeline: &Pipeline,
        n: usize,
        timeout: Duration,
    ) -> Result<(), IpcError> {
        match self.wait_for_subscribers(pipeline, n, timeout) {
            Err(e @ IpcError::NoSubscribers { .. }) => {
                tracing::warn!("{e}: starting anyway");
                self.update_connections()
            }
            other => other,
        }
    }
}

/// A subscriber plus, unless it is polled, the listener its WaitSet sleeps on.
pub struct Inbox<T: ZeroCopySend + Debug + Copy + 'static> {
    name: String,
    _factory: PubSubFactory<ipc::Service, T, ()>,
    _events: Option<EventFactory<ipc::Service>>,
    subscriber: Subscriber<ipc::Service, T, ()>,
    listener: Option<Listener<ipc::Service>>,
    /// The most samples one drain found waiting since [`Inbox::take_deepest`]: the queue
    /// depth this consumer let build up.
    deepest: Cell<u64>,
}

impl<T: ZeroCopySend + Debug + Copy + 'static> Inbox<T> {
    /// Whether publishers wake this inbox (it has a listener), or its owner polls it.
    pub fn is_woken(&self) -> bool {
        self.listener.is_some()
    }

    /// Attaches the listener to `waitset`, so that a publish wakes it; `None` for a polled
    /// inbox, which has nothing to attach.
    pub fn attach<'ws, 'me>(
        &'me self,
        waitset: &'ws WaitSet<ipc::Service>,
    ) -> Result<Option<WaitSetGuard<'ws, 'me, ipc::Service>>, IpcError> {
        self.listener
            .as_ref()
            .map(|listener| waitset.attach_notification(listener))
            .transpose()
            .map_err(|e| IpcError::waitset("attach a subscriber", boxed(e)))
    }

    /// Consumes pending wake-ups, then hands every queued sample to `f`; returns how many.
    pub fn drain(&self, mut f: impl FnMut(&T)) -> Result<usize, IpcError> {
        self.try_drain(|sample| {
            f(sample);
            Ok::<(), std::convert::Infallible>(())
        })
        .map(|handled| match handled {
            Ok(n) => n,
            Err(never) => match never {},
        })
    }

    /// As [`Inbox::drain`], but stops at the first sample `f` fails on (that sample is
    /// consumed; the rest stay queued). The outer error is IPC's, the inner one `f`'s.
    pub fn try_drain<E>(
        &self,
        mut f: impl FnMut(&T) -> Result<(), E>,
    ) -> Result<Result<usize, E>, IpcError> {
        if let Some(listener) = &self.listener {
            listener.try_wait(|_| {}).map_err(|e| IpcError::Transfer {
                op: "consume events",
                service: self.name.clone(),
                source: boxed(e),
            })?;
        }
        let mut n = 0;
        while let Some(sample) = self.subscriber.receive().map_err(|e| IpcError::Transfer {
            op: "receive",
            service: self.name.clone(),
            source: boxed(e),
        })? {
            n += 1;
            if let Err(e) = f(sample.payload()) {
                self.note_depth(n);
                return Ok(Err(e));
            }
        }
        self.note_depth(n);
        Ok(Ok(n))
    }

    fn note_depth(&self, drained: usize) {
        let drained = drained as u64;
        if drained > self.deepest.get() {
            self.deepest.set(drained);
        }
    }

    /// The deepest queue a drain found since the last call (samples), and starts again.
    pub fn take_deepest(&self) -> u64 {
        self.deepest.replace(0)
    }

    /// The service name.
    pub fn name(&self) -> &str {
        &self.name
    }
}

/// Whether SIGINT or SIGTERM asked this process to stop (the request is taken: ask once per
/// wake-up). Any other signal (SIGCONT after a Ctrl-Z or a SIGSTOP, a debugger attaching or
/// detaching) only interrupts a wait, and a flight process must not stop for it: iceoryx2
/// reports such an interrupted wait as `Interrupt`, exactly as it reports a SIGINT.
pub fn termination_requested() -> bool {
    iceoryx2_bb_posix::signal::SignalHandler::termination_requested()
}

/// `node.wait(cycle)` that is `true` only when the process was asked to stop; a wait cut
/// short by a harmless signal is just a shorter wait.
pub fn stop_requested(node: &Node<ipc::Service>, cycle: Duration) -> bool {
    match node.wait(cycle) {
        Ok(()) => false,
        Err(NodeWaitFailure::Interrupt) => termination_requested(),
        Err(_) => true,
    }
}

/// [`WaitSet::wait_and_process`] until the callback stops it or the process is asked to stop:
/// a wait cut short by a harmless signal (see [`termination_requested`]) goes on waiting.
pub fn wait_and_process<F>(
    waitset: &WaitSet<ipc::Service>,
    mut callback: F,
) -> Result<WaitSetRunResult, IpcError>
where
    F: FnMut(WaitSetAttachmentId<ipc::Service>) -> CallbackProgression,
{
    loop {
        match waitset.wait_and_process(&mut callback) {
            Ok(WaitSetRunResult::Interrupt) if !termination_requested() => continue,
            Ok(result) => return Ok(result),
            Err(e) => return Err(IpcError::waitset("wait", boxed(e))),
        }
    }
}

/// A WaitSet that returns on SIGINT/SIGTERM.
pub fn waitset() -> Result<WaitSet<ipc::Service>, IpcError> {
    WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
        .create::<ipc::Service>()
        .map_err(|e| IpcError::waitset("create", boxed(e)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn service_names_are_namespaced_by_prefix() {
        assert_eq!(Topic::Imu.service_name("p1"), "p1/imu/sample");
        assert_ne!(Topic::Imu.service_name("a"), Topic::Imu.service_name("b"));
    }

    #[test]
    fn data_queues_hold_at_least_one_second_at_2khz() {
        assert!(Topic::Imu.buffer_size() >= 2000);
        assert!(Topic::Attitude.buffer_size() >= 2000);
    }

    #[test]
    fn a_refused_name_keeps_the_error_that_refused_it_as_its_source() {
        use std::error::Error as _;
        let common = CommonConfig {
            prefix: "no/slashes".to_owned(),
            ..CommonConfig::default()
        };
        let Err(err) = Pipeline::open_named("t", &common) else {
            panic!("a prefix with a slash was accepted");
        };
        let source = err.source().expect("a source");
        assert!(
            source
                .downcast_ref::<crate::config::ConfigError>()
                .is_some(),
            "{source:?}"
        );
        // iceoryx2's own refusal of a file name, as iceoryx2 typed it.
        let err = domain_config("a/b").expect_err("a slash in a file name");
        assert!(matches!(err, IpcError::BadName { .. }));
        let source = err.source().expect("iceoryx2's error");
        assert!(err.to_string().ends_with(&source.to_string()), "{err}");
    }
}
