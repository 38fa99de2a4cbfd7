//! A MAVLink link that never blocks its user on a write.
//!
//! Every socket and port is non-blocking. A UDP datagram that the kernel does not take at once
//! is dropped; a stream (TCP, serial) keeps at most [`Link::MAX_PENDING`] bytes that did not go
//! yet and drops whole frames beyond that, so a frame is never cut in half. A dead peer (a TCP
//! server that went away, a serial adapter unplugged) is retried with a doubling wait up to one
//! second; what is sent meanwhile is dropped. Every dropped frame is counted. A `udpin` link
//! sends nowhere until its user chooses the peer ([`crate::peer`]) from what it received.
//!
//! ```no_run
//! use mavlink_wire::link::Link;
//! let mut link = Link::open(&"udpout:127.0.0.1:14550".parse().unwrap())?;
//! link.send(&[0xFD, 0, 0, 0, 0, 1, 1, 0, 0, 0, 0x12, 0x34]);
//! assert_eq!(link.counters().frames_sent + link.counters().frames_dropped, 1);
//! # Ok::<(), mavlink_wire::link::LinkError>(())
//! ```

use crate::url::LinkUrl;
use std::io::{self, Read, Write};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs, UdpSocket};
use std::os::fd::{AsRawFd, RawFd};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// The first reconnection attempt comes this soon after a failure; the wait doubles up to
/// [`MAX_BACKOFF`].
const FIRST_RETRY: Duration = Duration::from_millis(50);
const MAX_BACKOFF: Duration = Duration::from_secs(1);
/// How long a TCP connection attempt may take (it blocks: kept short).
const CONNECT_TIMEOUT: Duration = Duration::from_millis(200);

/// Errors that make a link unusable from the start (a later failure is retried instead).
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The host name does not resolve.
    #[error("cannot resolve {url}: {source}")]
    Resolve {
        /// The link.
        url: String,
        /// Why.
        #[source]
        source: io::Error,
    },
    /// The local UDP socket could not be bound.
    #[error("cannot bind {url}: {source} (is another program using the port?)")]
    Bind {
        /// The link.
        url: String,
        /// Why.
        #[source]
        source: io::Error,
    },
    /// The serial port could not be opened.
    #[error("cannot open the serial port {path}: {source}")]
    Serial {
        /// The device.
        path: PathBuf,
        /// serialport's error.
        #[source]
        source: serialport::Error,
    },
}

/// What a link did, since it was opened.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkCounters {
    /// Frames handed to the kernel (or queued on a stream, to follow at once).
    pub frames_sent: u64,
    /// Frames dropped: the kernel's buffer was full, the peer unknown or gone.
    pub frames_dropped: u64,
    /// Bytes received.
    pub bytes_received: u64,
    /// Times a lost stream came back.
    pub reconnects: u64,
}

/// A byte stream that can be polled: a TCP connection or a serial port.
trait Stream: Read + Write + AsRawFd + Send {}
impl<T: Read + Write + AsRawFd + Send> Stream for T {}

enum Kind {
    Udp {
        socket: UdpSocket,
        /// Where datagrams go: the target (udpout), or the peer the user chose (udpin: see
        /// [`crate::peer`]; a datagram's mere arrival never chooses it).
        peer: Option<SocketAddr>,
        /// The sender of the last datagram received.
        last_from: Option<SocketAddr>,
    },
    Stream {
        io: Option<Box<dyn Stream>>,
        /// Bytes of frames accepted but not yet written.
        pending: Vec<u8>,
        next_try: Instant,
        backoff: Duration,
        /// Whether it was ever up (the first connection is no reconnection).
        was_up: bool,
    },
}

/// An open link.
pub struct Link {
    url: LinkUrl,
    kind: Kind,
    counters: LinkCounters,
}

impl std::fmt::Debug for Link {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Link")
            .field("url", &self.url.to_string())
            .field("counters", &self.counters)
            .finish_non_exhaustive()
    }
}

fn resolve(url: &LinkUrl, host: &str, port: u16) -> Result<SocketAddr, LinkError> {
    (host, port)
        .to_socket_addrs()
        .and_then(|mut addrs| {
            addrs
                .next()
                .ok_or_else(|| io::Error::new(io::ErrorKind::NotFound, "the name has no address"))
        })
        .map_err(|source| LinkError::Resolve {
            url: url.to_string(),
            source,
        })
}

/// Whether an I/O error only means "not now".
fn not_now(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut | io::ErrorKind::Interrupted
    )
}

impl Link {
    /// Most bytes a stream keeps unsent before it drops frames: about 1 s of attitude at 50 Hz on
    /// a 115200-baud radio, 40 ms of everything at 1 kHz on a fast link.
    pub const MAX_PENDING: usize = 8 * 1024;

    /// Opens `url`. A TCP server that is not there yet is not an error: the link keeps trying.
    pub fn open(url: &LinkUrl) -> Result<Self, LinkError> {
        let kind = match url {
            LinkUrl::UdpOut { host, port } => {
                let target = resolve(url, host, *port)?;
                let local: SocketAddr = if target.is_ipv4() {
                    ([0, 0, 0, 0], 0).into()
                } else {
                    (std::net::Ipv6Addr::UNSPECIFIED, 0).into()
                };
                let socket = UdpSocket::bind(local).map_err(|source| LinkError::Bind {
                    url: url.to_string(),
                    source,
                })?;
                Kind::Udp {
                    socket,
                    peer: Some(target),
                    last_from: None,
                }
            }
            LinkUrl::UdpIn { host, port } => {
                let addr = resolve(url, host, *port)?;
                let socket = UdpSocket::bind(addr).map_err(|source| LinkError::Bind {
                    url: url.to_string(),
                    source,
                })?;
                Kind::Udp {
                    socket,
                    peer: None,
                    last_from: None,
                }
            }
            LinkUrl::TcpOut { host, port } => {
                resolve(url, host, *port)?;
                Kind::Stream {
                    io: None,
                    pending: Vec::new(),
                    next_try: Instant::now(),
                    backoff: FIRST_RETRY,
                    was_up: false,
                }
            }
            LinkUrl::Serial { path, baud } => {
                let port = open_serial(path, *baud)?;
                Kind::Stream {
                    io: Some(Box::new(port)),
                    pending: Vec::new(),
                    next_try: Instant::now(),
                    backoff: FIRST_RETRY,
                    was_up: true,
                }
            }
        };
        if let Kind::Udp { socket, .. } = &kind {
            socket
                .set_nonblocking(true)
                .map_err(|source| LinkError::Bind {
                    url: url.to_string(),
                    source,
                })?;
        }
        let mut link = Self {
            url: url.clone(),
            kind,
            counters: LinkCounters::default(),
        };
        link.reconnect_if_due();
        Ok(link)
    }

    /// The URL this link was opened with.
    pub fn url(&self) -> &LinkUrl {
        &self.url
    }

    /// What the link did so far.
    pub fn counters(&self) -> LinkCounters {
        self.counters
    }

    /// The local address of a UDP link (the port replies come to).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        match &self.kind {
            Kind::Udp { socket, .. } => socket.local_addr().ok(),
            Kind::Stream { .. } => None,
        }
    }

    /// Whether this is a `udpin` link (whose peer its user chooses with [`Self::set_peer`]).
    pub fn is_udp_in(&self) -> bool {
        matches!(self.url, LinkUrl::UdpIn { .. })
    }

    /// The sender of the last datagram [`Self::recv`] gave (UDP).
    pub fn last_sender(&self) -> Option<SocketAddr> {
        match &self.kind {
            Kind::Udp { last_from, .. } => *last_from,
            Kind::Stream { .. } => None,
        }
    }

    /// Sends datagrams to `addr` from now on (UDP; a stream has its one peer).
    pub fn set_peer(&mut self, addr: SocketAddr) {
        if let Kind::Udp { peer, .. } = &mut self.kind {
            if *peer != Some(addr) {
                tracing::info!(url = %self.url, "MAVLink peer {addr}");
                *peer = Some(addr);
            }
        }
    }

    /// Whether a frame sent now has somewhere to go (a UDP peer known, a stream connected).
    pub fn is_connected(&self) -> bool {
        match &self.kind {
            Kind::Udp { peer, .. } => peer.is_some(),
            Kind::Stream { io, .. } => io.is_some(),
        }
    }

    /// Sends one whole frame without blocking; `false` when it was dropped (and counted).
    pub fn send(&mut self, frame: &[u8]) -> bool {
        let sent = match &mut self.kind {
            Kind::Udp { socket, peer, .. } => match peer {
                Some(peer) => match socket.send_to(frame, *peer) {
                    Ok(_) => true,
                    Err(e) => {
                        if !not_now(&e) {
                            tracing::debug!(url = %self.url, "send failed: {e}");
                        }
                        false
                    }
                },
                None => false,
            },
            Kind::Stream { .. } => self.send_on_stream(frame),
        };
        if sent {
            self.counters.frames_sent += 1;
        } else {
            self.counters.frames_dropped += 1;
        }
        sent
    }

    fn send_on_stream(&mut self, frame: &[u8]) -> bool {
        self.reconnect_if_due();
        if !self.flush() {
            return false;
        }
        let Kind::Stream { io, pending, .. } = &mut self.kind else {
            return false;
        };
        let Some(stream) = io else {
            return false;
        };
        if !pending.is_empty() {
            // Earlier bytes are still waiting: this frame goes behind them, or not at all.
            if pending.len() + frame.len() > Self::MAX_PENDING {
                return false;
            }
            pending.extend_from_slice(frame);
            return true;
        }
        match stream.write(frame) {
            Ok(n) => {
                pending.extend_from_slice(&frame[n..]);
                true
            }
            Err(e) if not_now(&e) => {
                pending.extend_from_slice(frame);
                true
            }
            Err(e) => {
                self.stream_failed(&e);
                false
            }
        }
    }

    /// Writes what a stream still holds, as far as the kernel takes it now; `false` when the
    /// stream failed.
    pub fn flush(&mut self) -> bool {
        let Kind::Stream { io, pending, .. } = &mut self.kind else {
            return true;
        };
        let Some(stream) = io else {
            return false;
        };
        while !pending.is_empty() {
            match stream.write(pending) {
                Ok(0) => break,
                Ok(n) => {
                    pending.drain(..n);
                }
                Err(e) if not_now(&e) => break,
                Err(e) => {
                    self.stream_failed(&e);
                    return false;
                }
            }
        }
        true
    }

    /// Reads what has arrived into `buf` without blocking; 0 when nothing has. On UDP one call
    /// gives one datagram (a `buf` of 2 KiB holds any MAVLink frame).
    pub fn recv(&mut self, buf: &mut [u8]) -> usize {
        self.reconnect_if_due();
        let got = match &mut self.kind {
            Kind::Udp {
                socket, last_from, ..
            } => match socket.recv_from(buf) {
                Ok((n, from)) => {
                    *last_from = Some(from);
                    n
                }
                // ECONNREFUSED after an ICMP port unreachable: nobody listens yet.
                Err(_) => 0,
            },
            Kind::Stream { io, .. } => match io.as_mut().map(|s| s.read(buf)) {
                Some(Ok(0)) => {
                    let eof = io::Error::new(io::ErrorKind::UnexpectedEof, "closed by the peer");
                    self.stream_failed(&eof);
                    0
                }
                Some(Ok(n)) => n,
                Some(Err(e)) if not_now(&e) => 0,
                Some(Err(e)) => {
                    self.stream_failed(&e);
                    0
                }
                None => 0,
            },
        };
        self.counters.bytes_received += got as u64;
        got
    }

    /// Waits up to `timeout` for something to read (returns at once when there is).
    pub fn wait_readable(&mut self, timeout: Duration) -> bool {
        self.reconnect_if_due();
        let Some(fd) = self.raw_fd() else {
            std::thread::sleep(timeout.min(FIRST_RETRY));
            return false;
        };
        let mut pfd = libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        };
        let ms = timeout.as_millis().min(i32::MAX as u128) as libc::c_int;
        // SAFETY: one valid pollfd for the duration of the call.
        let n = unsafe { libc::poll(&mut pfd, 1, ms) };
        n > 0
    }

    /// The socket's or port's descriptor (none while a stream is down; a stream that
    /// reconnects has another).
    pub fn raw_fd(&self) -> Option<RawFd> {
        match &self.kind {
            Kind::Udp { socket, .. } => Some(socket.as_raw_fd()),
            Kind::Stream { io, .. } => io.as_ref().map(|s| s.as_raw_fd()),
        }
    }

    fn stream_failed(&mut self, err: &io::Error) {
        if let Kind::Stream {
            io,
            pending,
            next_try,
            backoff,
            ..
        } = &mut self.kind
        {
            if io.take().is_some() {
                tracing::warn!(url = %self.url, "MAVLink link lost ({err}); reconnecting");
                *backoff = FIRST_RETRY;
            }
            // Frames half written are lost with the connection; a new one starts clean.
            self.counters.frames_dropped += u64::from(!pending.is_empty());
            pending.clear();
            *next_try = Instant::now() + *backoff;
        }
    }

    /// For a stream that is down and due: one attempt to bring it back.
    fn reconnect_if_due(&mut self) {
        let Kind::Stream {
            io,
            next_try,
            backoff,
            was_up,
            ..
        } = &mut self.kind
        else {
            return;
        };
        if io.is_some() || Instant::now() < *next_try {
            return;
        }
        let opened: Result<Box<dyn Stream>, String> = match &self.url {
            LinkUrl::TcpOut { host, port } => (host.as_str(), *port)
                .to_socket_addrs()
                .map_err(|e| e.to_string())
                .and_then(|mut addrs| addrs.next().ok_or_else(|| "no address".to_owned()))
                .and_then(|addr| {
                    TcpStream::connect_timeout(&addr, CONNECT_TIMEOUT).map_err(|e| e.to_string())
                })
                .and_then(|s| {
                    s.set_nonblocking(true)
                        .and_then(|()| s.set_nodelay(true))
                        .map_err(|e| e.to_string())?;
                    Ok(Box::new(s) as Box<dyn Stream>)
                }),
            LinkUrl::Serial { path, baud } => open_serial(path, *baud)
                .map(|p| Box::new(p) as Box<dyn Stream>)
                .map_err(|e| e.to_string()),
            LinkUrl::UdpOut { .. } | LinkUrl::UdpIn { .. } => return,
        };
        match opened {
            Ok(stream) => {
                *io = Some(stream);
                *backoff = FIRST_RETRY;
                if *was_up {
                    self.counters.reconnects += 1;
                }
                *was_up = true;
                tracing::info!(url = %self.url, "MAVLink link up");
            }
            Err(why) => {
                tracing::debug!(url = %self.url, "MAVLink link not up ({why}); next try in {backoff:?}");
                *next_try = Instant::now() + *backoff;
                *backoff = (*backoff * 2).min(MAX_BACKOFF);
            }
        }
    }
}

fn open_serial(path: &std::path::Path, baud: u32) -> Result<serialport::TTYPort, LinkError> {
    // A zero timeout: a read or write that cannot proceed now returns at once.
    serialport::new(path.to_string_lossy(), baud)
        .timeout(Duration::ZERO)
        .open_native()
        .map_err(|source| LinkError::Serial {
            path: path.to_owned(),
            source,
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::net::TcpListener;

    #[test]
    fn udp_out_reaches_a_listener_and_learns_nothing_from_it() {
        let listener = UdpSocket::bind("127.0.0.1:0").unwrap();
        let port = listener.local_addr().unwrap().port();
        let mut link = Link::open(&format!("udpout:127.0.0.1:{port}").parse().unwrap()).unwrap();
        assert!(link.send(b"hello"));
        let mut buf = [0u8; 16];
        let (n, from) = listener.recv_from(&mut buf).unwrap();
        assert_eq!(&buf[..n], b"hello");
        // A reply comes back to the port the link sends from.
        listener.send_to(b"back", from).unwrap();
        assert!(link.wait_readable(Duration::from_secs(5)));
        assert_eq!(link.recv(&mut buf), 4);
        assert_eq!(link.counters().frames_sent, 1);
    }

    #[test]
    fn udp_in_drops_and_counts_until_its_user_chose_a_peer() {
        let mut link = Link::open(&"udpin:127.0.0.1:0".parse().unwrap()).unwrap();
        assert!(!link.send(b"nobody"));
        assert_eq!(link.counters().frames_dropped, 1);
        let addr = link.local_addr().unwrap();
        let peer = UdpSocket::bind("127.0.0.1:0").unwrap();
        peer.send_to(b"hi", addr).unwrap();
        assert!(link.wait_readable(Duration::from_secs(5)));
        let mut buf = [0u8; 16];
        assert_eq!(link.recv(&mut buf), 2);
        // A datagram alone chooses no peer.
        assert!(!link.send(b"still nobody"));
        let from = link.last_sender().unwrap();
        assert_eq!(from, peer.local_addr().unwrap());
        link.set_peer(from);
        assert!(link.send(b"to you"));
        let (n, _) = peer.recv_from(&mut buf).unwrap();
        assert_eq!(&buf[..n], b"to you");
    }

    #[test]
    fn a_tcp_server_that_never_reads_costs_dropped_frames_not_a_blocked_sender() {
        let server = TcpListener::bind("127.0.0.1:0").unwrap();
        let port = server.local_addr().unwrap().port();
        let mut link = Link::open(&format!("tcpout:127.0.0.1:{port}").parse().unwrap()).unwrap();
        let (_conn, _) = server.accept().unwrap();
        // GIVEN a server that accepts and then reads nothing, WHEN far more than the kernel's
        // buffers and our own are sent, THEN every call returns and the excess is counted.
        let frame = [0x55u8; 280];
        for _ in 0..20_000 {
            link.send(&frame);
        }
        let c = link.counters();
        assert_eq!(c.frames_sent + c.frames_dropped, 20_000);
        assert!(c.frames_dropped > 0, "{c:?}");
    }

    #[test]
    fn a_tcp_link_comes_back_when_its_server_does() {
        let server = TcpListener::bind("127.0.0.1:0").unwrap();
        let port = server.local_addr().unwrap().port();
        drop(server);
        let url: LinkUrl = format!("tcpout:127.0.0.1:{port}").parse().unwrap();
        let mut link = Link::open(&url).unwrap();
        assert!(!link.send(b"x"), "no server yet");
        let server = TcpListener::bind(("127.0.0.1", port)).unwrap();
        let deadline = Instant::now() + Duration::from_secs(10);
        while !link.send(b"x") {
            assert!(Instant::now() < deadline, "never reconnected");
            std::thread::sleep(Duration::from_millis(20));
        }
        let (mut conn, _) = server.accept().unwrap();
        let mut buf = [0u8; 1];
        conn.read_exact(&mut buf).unwrap();
        assert_eq!(&buf, b"x");
        // Its first connection is no reconnection.
        assert_eq!(link.counters().reconnects, 0);
    }
}
