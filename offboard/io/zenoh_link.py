"""Zenoh sessions for offboard (DESIGN section 6): explicit endpoints, loopback by default.

Defaults:

- the flight service is a *peer* that LISTENS on ``tcp/127.0.0.1:7447``
  (:func:`service_link`); ground stations are peers that CONNECT to it (:func:`ground_link`);
- multicast scouting and gossip are OFF (no traffic leaves the machine unless an endpoint says
  so); ``client_link`` connects to a ``zenohd`` router for real networks (``deploy/zenoh/``);
- authentication (``transport/auth/usrpwd``): a session with a ``dictionary_file`` accepts only
  peers that present a user/password found in it; a peer without valid credentials never
  connects, so its puts never arrive. The command path (:mod:`offboard.io.commands`) opens only
  on a session that has a dictionary;
- access control: a listening peer with a dictionary also carries Zenoh's access control,
  written from the dictionary's users and the roles of ``ZenohAuth``
  (:mod:`offboard.io.zenoh_acl`): only operators put commands, each under its own user name;
  a vehicle user puts only its own telemetry; nobody else puts anything.

Example::

    link = service_link("tcp/127.0.0.1:7447", auth=ZenohAuth.from_file("zenoh-auth.yaml"))
    with open_session(link) as session:
        ...

Only this module (and the other ``offboard.io`` modules) import zenoh.
"""

from __future__ import annotations

import contextlib
import json
import logging
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import zenoh

from offboard.config.errors import ConfigError
from offboard.config.links import ZENOH_ENDPOINT_RE
from offboard.config.schema import read_yaml
from offboard.io.zenoh_acl import DEFAULT_OPERATORS, AclError, access_control, read_users

log = logging.getLogger(__name__)

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
_ENDPOINT_RE = ZENOH_ENDPOINT_RE


class LinkConfigError(ValueError):
    """A bad link configuration (names the field and the rule)."""


@dataclass(frozen=True, slots=True)
class ZenohAuth:
    """User/password credentials and, for a session that accepts peers, the dictionary file
    (one ``user:password`` a line) of those it accepts."""

    user: str | None = None
    password: str | None = field(default=None, repr=False)
    dictionary_file: Path | None = None
    router_requires_auth: bool = False  # client mode: the router holds the dictionary
    # roles of the dictionary's users (offboard.io.zenoh_acl); any other user is a vehicle
    operators: tuple[str, ...] = DEFAULT_OPERATORS
    viewers: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if (self.user is None) != (self.password is None):
            raise LinkConfigError("zenoh auth: give both user and password, or neither")
        if self.dictionary_file is not None and not Path(self.dictionary_file).is_file():
            raise LinkConfigError(f"zenoh auth: dictionary_file {self.dictionary_file} not found")
        try:
            access_control([], self.operators, self.viewers)
        except AclError as exc:
            raise LinkConfigError(f"zenoh auth: {exc}") from None

    def acl(self) -> dict[str, Any] | None:
        """The access control of a session holding the dictionary (None without one)."""
        if self.dictionary_file is None:
            return None
        try:
            users = read_users(self.dictionary_file)
            return access_control(users, self.operators, self.viewers)
        except AclError as exc:
            raise LinkConfigError(f"zenoh auth: {exc}") from None

    @property
    def accepts_only_authenticated(self) -> bool:
        return self.dictionary_file is not None

    @classmethod
    def from_file(cls, path: str | Path) -> ZenohAuth:
        """Read ``user``, ``password``, ``dictionary_file`` (relative to the file) from YAML."""
        p = Path(path)
        try:
            doc: dict[str, Any] = dict(read_yaml(p))  # strict: duplicate keys are errors
        except ConfigError as exc:
            raise LinkConfigError(str(exc)) from None
        unknown = set(doc) - {
            "user",
            "password",
            "dictionary_file",
            "router_requires_auth",
            "operators",
            "viewers",
        }
        if unknown:
            raise LinkConfigError(f"{p}: unknown key(s) {sorted(unknown)}")
        for k in ("user", "password", "dictionary_file"):
            if k in doc and doc[k] is not None and not isinstance(doc[k], str):
                raise LinkConfigError(f"{p}: {k} must be a string")
        rra = doc.get("router_requires_auth", False)
        if not isinstance(rra, bool):
            raise LinkConfigError(f"{p}: router_requires_auth must be true or false")
        roles: dict[str, tuple[str, ...]] = {}
        for k in ("operators", "viewers"):
            v = doc.get(k)
            if v is None:
                continue
            if not isinstance(v, list) or not all(isinstance(u, str) for u in v):
                raise LinkConfigError(f"{p}: {k} must be a list of user names")
            roles[k] = tuple(v)
        dic = doc.get("dictionary_file")
        dic_path = None if dic is None else (p.parent / dic).resolve()
        try:
            return cls(doc.get("user"), doc.get("password"), dic_path, rra, **roles)
        except LinkConfigError as exc:
            raise LinkConfigError(f"{p}: {exc}") from None


@dataclass(frozen=True, slots=True)
class LinkConfig:
    """How to open a session. ``config_file`` (a zenoh JSON5 file) is read first, then the
    fields here override it."""

    mode: Literal["peer", "client"] = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    auth: ZenohAuth | None = None
    config_file: Path | None = None
    multicast_scouting: bool = False
    gossip: bool = False
    drop_wait_us: int = 1000  # how long a put waits on a full link queue before dropping

    def __post_init__(self) -> None:
        if self.mode not in ("peer", "client"):
            raise LinkConfigError(f"zenoh mode {self.mode!r}: must be 'peer' or 'client'")
        for name in ("listen", "connect"):
            for ep in getattr(self, name):
                if not isinstance(ep, str) or not _ENDPOINT_RE.match(ep):
                    raise LinkConfigError(
                        f"zenoh {name} endpoint {ep!r}: expected PROTO/ADDRESS, e.g. "
                        f"{DEFAULT_ENDPOINT}"
                    )
        if not 0 <= self.drop_wait_us <= 1_000_000:
            raise LinkConfigError(f"zenoh drop_wait_us={self.drop_wait_us}: 0..1000000")
        if self.mode == "client" and not self.connect:
            raise LinkConfigError("zenoh client mode needs a router endpoint to connect to")


def service_link(
    listen: str | Sequence[str] = DEFAULT_ENDPOINT, auth: ZenohAuth | None = None
) -> LinkConfig:
    """The flight service: a peer listening on ``listen`` (loopback by default)."""
    eps = (listen,) if isinstance(listen, str) else tuple(listen)
    return LinkConfig(mode="peer", listen=eps, auth=auth)


def ground_link(
    connect: str | Sequence[str] = DEFAULT_ENDPOINT, auth: ZenohAuth | None = None
) -> LinkConfig:
    """A ground station: a peer connecting to one or more vehicles' endpoints."""
    eps = (connect,) if isinstance(connect, str) else tuple(connect)
    return LinkConfig(mode="peer", connect=eps, auth=auth)


def client_link(router: str = DEFAULT_ENDPOINT, auth: ZenohAuth | None = None) -> LinkConfig:
    """Client mode to a zenohd router (real networks, ``deploy/zenoh/router.json5``)."""
    return LinkConfig(mode="client", connect=(router,), auth=auth)


def build_config(link: LinkConfig) -> zenoh.Config:
    """The zenoh.Config of ``link`` (loopback-only, no scouting unless asked)."""
    cfg = zenoh.Config.from_file(str(link.config_file)) if link.config_file else zenoh.Config()

    def put(k: str, v: Any) -> None:
        cfg.insert_json5(k, json.dumps(v))

    put("mode", link.mode)
    put("scouting/multicast/enabled", link.multicast_scouting)
    put("scouting/gossip/enabled", link.gossip)
    put("transport/link/tx/queue/congestion_control/drop/wait_before_drop", link.drop_wait_us)
    for prio in ("real_time", "interactive_high", "data_high", "data"):
        put(f"transport/link/tx/queue/size/{prio}", 8)  # batches: rides out short CPU stalls
    if link.listen:
        put("listen/endpoints", list(link.listen))
    elif link.config_file is None:
        put("listen/endpoints", [])  # a ground peer listens nowhere: it only connects
    if link.connect:
        put("connect/endpoints", list(link.connect))
    if link.auth is not None:
        if link.auth.user is not None:
            put("transport/auth/usrpwd/user", link.auth.user)
            put("transport/auth/usrpwd/password", link.auth.password)
        if link.auth.dictionary_file is not None:
            put("transport/auth/usrpwd/dictionary_file", str(link.auth.dictionary_file))
            # only where peers authenticate to this session: on an opener the remote side
            # presents no user name, so every rule would deny it
            acl = link.auth.acl()
            if acl is not None and link.mode == "peer" and link.listen:
                put("access_control", acl)
    return cfg


Callback = Callable[[str, bytes, str], None]


class Session:
    """A thin, typed wrapper of a zenoh session; callbacks get (key, payload, encoding) on
    Zenoh's threads (hop to asyncio with ``loop.call_soon_threadsafe``)."""

    def __init__(self, link: LinkConfig) -> None:
        self.link = link
        self._z = zenoh.open(build_config(link))
        self._lock = threading.Lock()
        self._closed = False
        self._subs: list[Any] = []

    @property
    def authenticated(self) -> bool:
        """True when everything that reaches this session was authenticated: a peer with a
        dictionary that listens and connects nowhere (it accepts only peers whose credentials
        are in it, under its access control; a peer it connected to would not have shown
        any), or a client with credentials whose router is declared to require them
        (``router_requires_auth``)."""
        a = self.link.auth
        if a is None:
            return False
        if self.link.mode == "peer":
            return a.accepts_only_authenticated and bool(self.link.listen) and not self.link.connect
        return a.user is not None and a.router_requires_auth

    @property
    def zid(self) -> str:
        return str(self._z.info.zid())

    def peers(self) -> list[str]:
        """Zenoh ids of the connected peers (and routers)."""
        return [str(z) for z in self._z.info.peers_zid()] + [
            str(z) for z in self._z.info.routers_zid()
        ]

    def declare_publisher(
        self, key_expr: str, encoding: str, priority: str = "data", express: bool = False
    ) -> Any:
        """A publisher that DROPS when the network is congested (never blocks)."""
        prio = {
            "realtime": zenoh.Priority.REAL_TIME,
            "interactive": zenoh.Priority.INTERACTIVE_HIGH,
            "data_high": zenoh.Priority.DATA_HIGH,
            "data": zenoh.Priority.DATA,
        }[priority]
        return self._z.declare_publisher(
            key_expr,
            encoding=zenoh.Encoding(encoding),
            congestion_control=zenoh.CongestionControl.DROP,
            priority=prio,
            express=express,
        )

    def put(self, key_expr: str, payload: bytes, encoding: str) -> None:
        self._z.put(
            key_expr,
            payload,
            encoding=zenoh.Encoding(encoding),
            congestion_control=zenoh.CongestionControl.DROP,
        )

    def subscribe(self, key_expr: str, callback: Callback, remote_only: bool = False) -> Any:
        """Subscribe ``callback(key, payload, encoding)``; the handle lives with the session."""

        def on_sample(sample: zenoh.Sample) -> None:
            callback(str(sample.key_expr), sample.payload.to_bytes(), str(sample.encoding))

        origin = zenoh.Locality.REMOTE if remote_only else zenoh.Locality.ANY
        sub = self._z.declare_subscriber(key_expr, on_sample, allowed_origin=origin)
        with self._lock:
            self._subs.append(sub)
        return sub

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            subs, self._subs = self._subs, []
        for s in subs:
            with contextlib.suppress(Exception):  # the session may already be closed
                s.undeclare()
        try:
            self._z.close()  # type: ignore[no-untyped-call]
        except zenoh.ZError as exc:  # e.g. a callback still blocked: the runtime goes anyway
            log.warning("zenoh session close: %s", exc)

    def __enter__(self) -> Session:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_session(link: LinkConfig) -> Session:
    return Session(link)
