"""What the tests' pymavlink peers (`mavlink_*.py` beside this file) have in common: a UDP
socket on loopback, a sender and a parser of the common dialect, MAVLink 2 signing, the
heartbeat, and the JSON each writes for its test to read.

Python puts a script's own folder first on its path, so each peer imports this as
`import mavlink_peer` wherever the test runs it from.
"""
import argparse, json, socket, time

from pymavlink.dialects.v20 import common as mavlink

# MAVLink 2 signing counts time in 10 µs from 2015-01-01 00:00 UTC.
SIGNING_EPOCH_UNIX_S = 1420070400


def sign_with(mav, key_hex, verify=None):
    """MAVLink 2 signing with the 64-hex-digit key: `mav` signs what it sends (timestamps from
    now), `verify` (a parser) takes only frames signed with the key."""
    key = bytes.fromhex(key_hex)
    mav.signing.secret_key = key
    mav.signing.link_id = 0
    mav.signing.timestamp = int((time.time() - SIGNING_EPOCH_UNIX_S) * 100000)
    mav.signing.sign_outgoing = True
    if verify is not None:
        verify.signing.secret_key = key


class Out:
    """Where a pymavlink sender writes: datagrams to `to`, nowhere while `to` is None (a peer
    that answers whoever spoke to it learns `to` from the first datagram)."""

    def __init__(self, sock, to=None):
        self.sock, self.to = sock, to

    def write(self, buf):
        if self.to is not None:
            self.sock.sendto(buf, self.to)


def sender_arguments(sysid, duration, key_help):
    """The options of a peer that sends to a pipeline's `udpin` port: the port (`--to`), its
    JSON (`--out`), its system id (`--sysid`), for how long (`--duration`, s), a signing key
    (`--key`, 64 hex digits)."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--to", type=int, required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--sysid", type=int, default=sysid)
    ap.add_argument("--duration", type=float, default=duration)
    ap.add_argument("--key", default=None, help=key_help)
    return ap


def udp_socket(timeout=0.0, big_buffer=False):
    """A UDP socket bound to a free port on loopback; `timeout` 0 makes it non-blocking. A
    4 MiB receive buffer (`big_buffer`) keeps a peer that reads a 1 kHz stream in bursts from
    losing datagrams."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    if big_buffer:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(timeout)
    return sock


def sender(sock, to_port, sysid, compid):
    """A pymavlink sender from `sock` to the pipeline's port on loopback, as `sysid`/`compid`."""
    return mavlink.MAVLink(Out(sock, ("127.0.0.1", to_port)), srcSystem=sysid,
                           srcComponent=compid)


def parser():
    """A pymavlink parser that resynchronises after garbage rather than giving up."""
    p = mavlink.MAVLink(None)
    p.robust_parsing = True
    return p


def decoded(p, data):
    """The messages `p` decoded from one datagram, garbage left out."""
    return [m for m in p.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]


def heartbeat(mav, mav_type, autopilot):
    """One HEARTBEAT, active, no mode."""
    mav.heartbeat_send(mav_type, autopilot, 0, 0, mavlink.MAV_STATE_ACTIVE)


def write_json(path, value):
    """What the peer saw, for its test."""
    with open(path, "w") as f:
        json.dump(value, f)
