"""Link URLs as MAVSDK writes them (``udpin://0.0.0.0:14540``, ``udpout://HOST:PORT``,
``serial:///dev/ttyACM0:921600``): parsed and validated at config load, opened by
``offboard.io.mavlink_link``. Pure parsing (termios only for the table of baud rates)."""

from __future__ import annotations

import re
from dataclasses import dataclass

ZENOH_ENDPOINT_RE = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream)/.+$")


def check_zenoh_endpoint(ep: object, what: str = "endpoint") -> str:
    """A Zenoh locator ``PROTO/ADDRESS`` (``tcp/127.0.0.1:7447``); LinkError naming it otherwise."""
    if not isinstance(ep, str) or not ZENOH_ENDPOINT_RE.match(ep):
        raise LinkError(f"zenoh {what} {ep!r}: expected PROTO/ADDRESS, e.g. tcp/127.0.0.1:7447")
    return ep


class LinkError(ValueError):
    """A link that cannot be opened or a URL that cannot be understood (names the URL)."""


@dataclass(frozen=True, slots=True)
class LinkUrl:
    kind: str  # "udpin" | "udpout" | "serial"
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0


def parse_url(url: str) -> LinkUrl:
    """Parse a MAVSDK-style link URL; raises LinkError naming the URL and the rule broken."""
    scheme, sep, rest = url.partition("://")
    if not sep:
        raise LinkError(f"link url {url!r}: expected scheme://..., e.g. udpin://0.0.0.0:14540")
    if scheme in ("udpin", "udpout", "udp"):
        host, colon, port_s = rest.rpartition(":")
        if not colon or not host:
            raise LinkError(f"link url {url!r}: expected {scheme}://HOST:PORT")
        try:
            port = int(port_s)
        except ValueError:
            raise LinkError(f"link url {url!r}: port {port_s!r} is not a number") from None
        if not 0 < port < 65536:
            raise LinkError(f"link url {url!r}: port {port} out of range 1-65535")
        return LinkUrl("udpin" if scheme in ("udpin", "udp") else "udpout", host=host, port=port)
    if scheme == "serial":
        device, colon, baud_s = rest.rpartition(":")
        if not colon or not device.startswith("/"):
            raise LinkError(f"link url {url!r}: expected serial:///dev/NAME:BAUD")
        try:
            baud = int(baud_s)
        except ValueError:
            raise LinkError(f"link url {url!r}: baud {baud_s!r} is not a number") from None
        if baud not in BAUDS:
            raise LinkError(f"link url {url!r}: unsupported baud {baud} (one of {sorted(BAUDS)})")
        return LinkUrl("serial", device=device, baud=baud)
    raise LinkError(f"link url {url!r}: unknown scheme {scheme!r} (udpin, udpout or serial)")


def _baud_table() -> dict[int, int]:
    import termios

    out: dict[int, int] = {}
    for b in (
        9600,
        19200,
        38400,
        57600,
        115200,
        230400,
        460800,
        500000,
        921600,
        1000000,
        1500000,
        2000000,
        3000000,
    ):
        const = getattr(termios, f"B{b}", None)
        if const is not None:
            out[b] = const
    return out


BAUDS = _baud_table()
