//! Where a MAVLink link goes, written as MAVProxy and QGroundControl users write it.
//!
//! ```
//! use mavlink_wire::url::LinkUrl;
//! let url: LinkUrl = "udpout:127.0.0.1:14550".parse().unwrap();
//! assert_eq!(url, LinkUrl::UdpOut { host: "127.0.0.1".into(), port: 14550 });
//! let fc: LinkUrl = "serial:/dev/ttyAMA0:921600".parse().unwrap();
//! assert_eq!(fc.to_string(), "serial:/dev/ttyAMA0:921600");
//! ```

use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;

/// The forms a link URL takes, for error messages and `--help`.
pub const URL_FORMS: &str =
    "udpout:HOST:PORT, udpin:HOST:PORT, tcpout:HOST:PORT or serial:DEVICE:BAUD";

/// A MAVLink link.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum LinkUrl {
    /// Send UDP datagrams to `HOST:PORT` (a ground station listening on 14550); replies come
    /// back to the port the link sends from.
    UdpOut {
        /// Host name or address.
        host: String,
        /// UDP port.
        port: u16,
    },
    /// Listen on `HOST:PORT` (`0.0.0.0` for every interface); send to whoever was heard last.
    UdpIn {
        /// Address to bind.
        host: String,
        /// UDP port.
        port: u16,
    },
    /// Connect to a TCP server at `HOST:PORT` (e.g. SITL's 5760, mavlink-router's 5760),
    /// reconnecting when it goes away.
    TcpOut {
        /// Host name or address.
        host: String,
        /// TCP port.
        port: u16,
    },
    /// A serial port at a baud rate (the flight controller's TELEM2 at 921600).
    Serial {
        /// The device, e.g. /dev/ttyAMA0.
        path: PathBuf,
        /// Bits per second.
        baud: u32,
    },
}

/// A link URL that does not parse.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("bad MAVLink URL {url:?}: {why}; expected {URL_FORMS}")]
pub struct UrlError {
    /// The URL as given.
    pub url: String,
    /// What is wrong with it.
    pub why: &'static str,
}

impl LinkUrl {
    /// `HOST:PORT` of a network link, `None` for a serial one.
    pub fn host_port(&self) -> Option<(&str, u16)> {
        match self {
            Self::UdpOut { host, port }
            | Self::UdpIn { host, port }
            | Self::TcpOut { host, port } => Some((host, *port)),
            Self::Serial { .. } => None,
        }
    }
}

/// `HOST:PORT` split at its last colon (`[::1]:14550` keeps its brackets off).
fn host_port(url: &str, rest: &str) -> Result<(String, u16), UrlError> {
    let bad = |why| UrlError {
        url: url.to_owned(),
        why,
    };
    let (host, port) = rest.rsplit_once(':').ok_or_else(|| bad("no port"))?;
    let host = host.trim_start_matches('[').trim_end_matches(']');
    if host.is_empty() {
        return Err(bad("no host"));
    }
    let port = port
        .parse::<u16>()
        .map_err(|_| bad("the port is not a number from 0 to 65535"))?;
    Ok((host.to_owned(), port))
}

impl FromStr for LinkUrl {
    type Err = UrlError;

    fn from_str(url: &str) -> Result<Self, Self::Err> {
        let bad = |why| UrlError {
            url: url.to_owned(),
            why,
        };
        let (scheme, rest) = url.split_once(':').ok_or_else(|| bad("no scheme"))?;
        match scheme {
            "udpout" | "udp" => {
                let (host, port) = host_port(url, rest)?;
                Ok(Self::UdpOut { host, port })
            }
            "udpin" => {
                let (host, port) = host_port(url, rest)?;
                Ok(Self::UdpIn { host, port })
            }
            "tcpout" | "tcp" => {
                let (host, port) = host_port(url, rest)?;
                Ok(Self::TcpOut { host, port })
            }
            "serial" => {
                let (path, baud) = rest.rsplit_once(':').ok_or_else(|| bad("no baud rate"))?;
                if path.is_empty() {
                    return Err(bad("no device"));
                }
                let baud = baud
                    .parse::<u32>()
                    .ok()
                    .filter(|b| *b > 0)
                    .ok_or_else(|| bad("the baud rate is not a positive number"))?;
                Ok(Self::Serial {
                    path: PathBuf::from(path),
                    baud,
                })
            }
            _ => Err(bad("unknown scheme")),
        }
    }
}

impl fmt::Display for LinkUrl {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let bracket = |host: &str| {
            if host.contains(':') {
                format!("[{host}]")
            } else {
                host.to_owned()
            }
        };
        match self {
            Self::UdpOut { host, port } => write!(f, "udpout:{}:{port}", bracket(host)),
            Self::UdpIn { host, port } => write!(f, "udpin:{}:{port}", bracket(host)),
            Self::TcpOut { host, port } => write!(f, "tcpout:{}:{port}", bracket(host)),
            Self::Serial { path, baud } => write!(f, "serial:{}:{baud}", path.display()),
        }
    }
}

impl TryFrom<String> for LinkUrl {
    type Error = UrlError;

    fn try_from(s: String) -> Result<Self, Self::Error> {
        s.parse()
    }
}

impl From<LinkUrl> for String {
    fn from(url: LinkUrl) -> Self {
        url.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_form_round_trips_through_text() {
        for text in [
            "udpout:127.0.0.1:14550",
            "udpin:0.0.0.0:14550",
            "tcpout:localhost:5760",
            "serial:/dev/ttyAMA0:921600",
            "udpout:[::1]:14550",
        ] {
            let url: LinkUrl = text.parse().unwrap();
            assert_eq!(url.to_string(), text);
        }
    }

    #[test]
    fn mavproxy_short_forms_are_accepted() {
        assert_eq!(
            "udp:10.0.0.2:14550".parse::<LinkUrl>().unwrap(),
            LinkUrl::UdpOut {
                host: "10.0.0.2".into(),
                port: 14550
            }
        );
        assert!(matches!(
            "tcp:h:1".parse::<LinkUrl>().unwrap(),
            LinkUrl::TcpOut { .. }
        ));
    }

    #[test]
    fn a_bad_url_says_what_is_wrong_and_lists_the_forms() {
        for (bad, why) in [
            ("udpout:127.0.0.1", "port"),
            ("udpout:127.0.0.1:99999", "port"),
            ("udpout::14550", "host"),
            ("serial:/dev/ttyS0", "baud"),
            ("serial:/dev/ttyS0:fast", "baud"),
            ("http://x", "scheme"),
            ("14550", "scheme"),
        ] {
            let err = bad.parse::<LinkUrl>().unwrap_err();
            let text = err.to_string();
            assert!(
                text.contains(why) && text.contains(URL_FORMS),
                "{bad}: {text}"
            );
        }
    }
}
