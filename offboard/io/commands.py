"""Ground -> drone commands over ``offboard/<vehicle_id>/cmd/<name>``, acknowledged on
``offboard/<vehicle_id>/ack`` (DESIGN sections 6 and 7).

Commands: ``land``, ``hold``, ``abort-mission``, ``start-mission NAME``, ``kill`` (emergency
motor stop: a forced disarm, the vehicle falls; same authentication). A command is a JSON
document (encoding ``application/json;offboard.cmd/1``)::

    {"schema": "offboard.cmd/1", "name": "start-mission", "arg": "figure8",
     "id": "<32 hex>", "seq": <sender's time_ns>, "t_unix": <s>, "sender": "ground-1"}

and its acknowledgement (``application/json;offboard.ack/1``)::

    {"schema": "offboard.ack/1", "id": ..., "name": ..., "ok": true|false, "reason": "...",
     "t_unix": ...}

Security: no command path is open by default. :class:`CommandServer` refuses to start on a
session that does not require authentication (a ``transport/auth/usrpwd`` dictionary): on such
a session only peers with valid credentials connect, so an unauthenticated sender's puts never
arrive. On top of that the server rejects, logs and NACKs: malformed documents, unknown
commands, a key/name mismatch, stale commands (``|now - t_unix| > max_age_s``), replays (an
``id`` already seen, or a ``seq`` not greater than the last one from that sender).

API for the flight service::

    async def on_command(cmd: Command) -> Verdict:      # runs ON the asyncio loop
        if cmd.name == "land": ...; return Verdict(True, "landing")
        return Verdict(False, "not now")

    server = CommandServer(session, "uav1", on_command, loop=asyncio.get_running_loop(),
                           on_event=pub.event)          # optional: log commands as events
    server.start()  ...  server.close()

The handler may be a plain function or a coroutine function returning a :class:`Verdict`
(or a bool). Zenoh's callback thread only validates; the handler runs on ``loop`` through
``loop.call_soon_threadsafe``.
"""

from __future__ import annotations

import asyncio
import collections
import inspect
import json
import logging
import math
import re
import threading
import time
import uuid
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any

from offboard.io import telemetry as tm
from offboard.io.zenoh_link import Session

log = logging.getLogger(__name__)

COMMAND_NAMES = ("land", "hold", "abort-mission", "start-mission", "kill")
CMD_SCHEMA = "offboard.cmd/1"
ACK_SCHEMA = "offboard.ack/1"
CMD_ENCODING = "application/json;offboard.cmd/1"
ACK_ENCODING = "application/json;offboard.ack/1"
_ID_RE = re.compile(r"^[0-9a-f]{32}$")
_ARG_RE = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")
_SENDER_RE = re.compile(r"^[A-Za-z0-9_.@-]{1,64}$")


class CommandPathClosed(RuntimeError):
    """Raised when a command server would open on an unauthenticated session."""


class CommandError(ValueError):
    """A malformed command (the text says which field and why)."""


@dataclass(frozen=True, slots=True)
class Command:
    name: str
    arg: str = ""
    id: str = field(default_factory=lambda: uuid.uuid4().hex)
    seq: int = field(default_factory=time.time_ns)
    t_unix: float = field(default_factory=time.time)
    sender: str = "ground"

    def to_json(self) -> bytes:
        return json.dumps(
            {
                "schema": CMD_SCHEMA,
                "name": self.name,
                "arg": self.arg,
                "id": self.id,
                "seq": self.seq,
                "t_unix": self.t_unix,
                "sender": self.sender,
            },
            separators=(",", ":"),
        ).encode()


@dataclass(frozen=True, slots=True)
class Verdict:
    ok: bool
    reason: str = ""


@dataclass(frozen=True, slots=True)
class Ack:
    id: str
    name: str
    ok: bool
    reason: str
    t_unix: float

    def to_json(self) -> bytes:
        return json.dumps(
            {
                "schema": ACK_SCHEMA,
                "id": self.id,
                "name": self.name,
                "ok": self.ok,
                "reason": self.reason,
                "t_unix": self.t_unix,
            },
            separators=(",", ":"),
        ).encode()

    @classmethod
    def from_json(cls, payload: bytes) -> Ack:
        try:
            d = json.loads(payload)
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise CommandError(f"ack: bad JSON ({exc})") from exc
        if not isinstance(d, dict) or d.get("schema") != ACK_SCHEMA:
            raise CommandError(f"ack: expected schema {ACK_SCHEMA}")
        try:
            return cls(
                str(d["id"]), str(d["name"]), bool(d["ok"]), str(d["reason"]), float(d["t_unix"])
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise CommandError(f"ack: bad field ({exc})") from exc


def validate_command(name: str, arg: str = "") -> None:
    """Check a command name and argument (CommandError naming what is wrong)."""
    if name not in COMMAND_NAMES:
        raise CommandError(f"command {name!r}: unknown (choose from {', '.join(COMMAND_NAMES)})")
    if name == "start-mission":
        if not _ARG_RE.match(arg):
            raise CommandError("start-mission: needs a mission NAME ([A-Za-z0-9_.-], 1-64)")
    elif arg:
        raise CommandError(f"command {name!r}: takes no argument (got {arg!r})")


def parse_command(payload: bytes, key_name: str | None = None) -> Command:
    """Parse and validate a command document; CommandError on any defect."""
    if len(payload) > 4096:
        raise CommandError(f"command: {len(payload)} bytes, at most 4096")
    try:
        d = json.loads(payload)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CommandError(f"command: bad JSON ({exc})") from exc
    if not isinstance(d, dict):
        raise CommandError("command: not a JSON object")
    if d.get("schema") != CMD_SCHEMA:
        raise CommandError(f"command: schema {d.get('schema')!r}, expected {CMD_SCHEMA!r}")
    for k, typ in (("name", str), ("arg", str), ("id", str), ("seq", int), ("sender", str)):
        if not isinstance(d.get(k), typ) or isinstance(d.get(k), bool):
            raise CommandError(f"command: field {k!r} missing or not a {typ.__name__}")
    t = d.get("t_unix")
    if isinstance(t, bool) or not isinstance(t, int | float) or not math.isfinite(t):
        raise CommandError("command: field 't_unix' missing or not a finite number")
    if not _ID_RE.match(d["id"]):
        raise CommandError("command: 'id' must be 32 lowercase hex digits")
    if not _SENDER_RE.match(d["sender"]):
        raise CommandError("command: bad 'sender'")
    validate_command(d["name"], d["arg"])
    if key_name is not None and key_name != d["name"]:
        raise CommandError(f"command: key says {key_name!r}, payload says {d['name']!r}")
    return Command(d["name"], d["arg"], d["id"], d["seq"], float(t), d["sender"])


Handler = Callable[[Command], "Verdict | bool | Awaitable[Verdict | bool]"]


@dataclass(slots=True)
class CommandStats:
    accepted: int = 0
    executed: int = 0
    rejected: collections.Counter[str] = field(default_factory=collections.Counter)


class CommandServer:
    """The vehicle's end of the command path (see the module docstring)."""

    def __init__(
        self,
        session: Session,
        vehicle_id: str,
        handler: Handler,
        loop: asyncio.AbstractEventLoop | None = None,
        max_age_s: float = 5.0,
        on_event: Callable[..., None] | None = None,
        wall: Callable[[], float] = time.time,
    ) -> None:
        if not session.authenticated:
            raise CommandPathClosed(
                "command path refused: the Zenoh session does not require authentication "
                "(set transport/auth/usrpwd with a dictionary_file; see deploy/zenoh/)"
            )
        self.vehicle_id = tm.check_vehicle_id(vehicle_id)
        self._session = session
        self._handler = handler
        self._loop = loop
        self._max_age_s = max_age_s
        self._on_event = on_event
        self._wall = wall
        self._lock = threading.Lock()
        self._seen: collections.OrderedDict[str, None] = collections.OrderedDict()
        self._last_seq: dict[str, int] = {}
        self._tasks: set[asyncio.Future[Any]] = set()
        self.stats = CommandStats()
        self._prefix = f"{tm.ROOT}/{self.vehicle_id}/cmd/"
        self._ack_key = tm.key(self.vehicle_id, "ack")
        self._sub: Any = None

    def start(self) -> CommandServer:
        if self._sub is None:
            self._sub = self._session.subscribe(self._prefix + "**", self._on_sample, True)
        return self

    def close(self) -> None:
        if self._sub is not None:
            try:
                self._sub.undeclare()
            except Exception as exc:  # the session may be closed already
                log.debug("command subscriber undeclare: %s", exc)
            self._sub = None

    # zenoh thread
    def _on_sample(self, key: str, payload: bytes, _encoding: str) -> None:
        key_name = key[len(self._prefix) :] if key.startswith(self._prefix) else None
        try:
            cmd = parse_command(payload, key_name)
        except CommandError as exc:
            self._reject(None, key_name or "?", "malformed", str(exc))
            return
        now = self._wall()
        with self._lock:
            if abs(now - cmd.t_unix) > self._max_age_s:
                reason = "stale"
            elif cmd.id in self._seen or cmd.seq <= self._last_seq.get(cmd.sender, -1):
                reason = "replayed"
            else:
                reason = ""
                self._seen[cmd.id] = None
                if len(self._seen) > 4096:
                    self._seen.popitem(last=False)
                self._last_seq[cmd.sender] = cmd.seq
        if reason:
            self._reject(cmd.id, cmd.name, reason, f"{cmd.name} from {cmd.sender} ({cmd.id})")
            return
        self.stats.accepted += 1
        log.info("command %s %s from %s accepted (%s)", cmd.name, cmd.arg, cmd.sender, cmd.id)
        if self._loop is None:
            self._finish(cmd, self._call(cmd))
            return
        try:
            self._loop.call_soon_threadsafe(self._dispatch, cmd)
        except RuntimeError:  # the service's loop is closed: shutting down
            self._ack(Ack(cmd.id, cmd.name, False, "vehicle shutting down", self._wall()))

    def _reject(self, cmd_id: str | None, name: str, reason: str, detail: str) -> None:
        self.stats.rejected[reason] += 1
        log.warning("command rejected (%s): %s", reason, detail)
        if self._on_event is not None:
            self._on_event("command-rejected", f"{reason}: {detail}", "warning")
        if cmd_id is not None:
            self._ack(Ack(cmd_id, name, False, reason, self._wall()))

    def _call(self, cmd: Command) -> Any:
        try:
            return self._handler(cmd)
        except Exception as exc:
            log.exception("command handler failed on %s", cmd.name)
            return Verdict(False, f"handler error: {exc}")

    # asyncio loop
    def _dispatch(self, cmd: Command) -> None:
        res = self._call(cmd)
        if inspect.isawaitable(res):
            fut = asyncio.ensure_future(res)
            self._tasks.add(fut)

            def done(f: asyncio.Future[Any]) -> None:
                self._tasks.discard(f)
                if f.cancelled():
                    self._finish(cmd, Verdict(False, "cancelled"))
                elif f.exception() is not None:
                    self._finish(cmd, Verdict(False, f"handler error: {f.exception()}"))
                else:
                    self._finish(cmd, f.result())

            fut.add_done_callback(done)
        else:
            self._finish(cmd, res)

    def _finish(self, cmd: Command, res: Any) -> None:
        v = res if isinstance(res, Verdict) else Verdict(bool(res), "")
        if v.ok:
            self.stats.executed += 1
        if self._on_event is not None:
            level = "info" if v.ok else "warning"
            self._on_event(
                "command",
                f"{cmd.name} {cmd.arg} from {cmd.sender}: "
                f"{'ok' if v.ok else 'refused'} {v.reason}".strip(),
                level,
            )
        self._ack(Ack(cmd.id, cmd.name, v.ok, v.reason, self._wall()))

    def _ack(self, ack: Ack) -> None:
        try:
            self._session.put(self._ack_key, ack.to_json(), ACK_ENCODING)
        except Exception as exc:
            log.warning("ack %s not sent: %s", ack.id, exc)


class CommandClient:
    """The ground station's end: ``send`` puts a command and waits for its acknowledgement."""

    def __init__(self, session: Session, sender: str = "ground") -> None:
        if not _SENDER_RE.match(sender):
            raise CommandError(f"sender {sender!r}: use [A-Za-z0-9_.@-], 1-64 characters")
        self._session = session
        self.sender = sender
        self._lock = threading.Lock()
        self._waiting: dict[str, tuple[threading.Event, list[Ack]]] = {}
        self._subs: set[str] = set()

    def _ensure_ack_sub(self, vehicle_id: str) -> None:
        k = tm.key(vehicle_id, "ack")
        with self._lock:
            if k in self._subs:
                return
            self._subs.add(k)
        self._session.subscribe(k, self._on_ack)

    def _on_ack(self, _key: str, payload: bytes, _enc: str) -> None:
        try:
            ack = Ack.from_json(payload)
        except CommandError as exc:
            log.warning("bad ack: %s", exc)
            return
        with self._lock:
            w = self._waiting.get(ack.id)
        if w is not None:
            w[1].append(ack)
            w[0].set()

    def prepare(self, vehicle_id: str) -> None:
        """Subscribe to the vehicle's acks ahead of the first command."""
        self._ensure_ack_sub(vehicle_id)

    def send(self, vehicle_id: str, name: str, arg: str = "", timeout_s: float = 3.0) -> Ack | None:
        """Send a command; the Ack, or None when none came within ``timeout_s``."""
        validate_command(name, arg)
        self._ensure_ack_sub(vehicle_id)
        cmd = Command(name, arg, sender=self.sender)
        return self.send_raw(vehicle_id, name, cmd.to_json(), cmd.id, timeout_s)

    def send_raw(
        self, vehicle_id: str, key_name: str, payload: bytes, cmd_id: str, timeout_s: float
    ) -> Ack | None:
        """Put an arbitrary payload on ``cmd/<key_name>`` (tests: malformed and replayed)."""
        self._ensure_ack_sub(vehicle_id)
        ev = threading.Event()
        box: list[Ack] = []
        with self._lock:
            self._waiting[cmd_id] = (ev, box)
        try:
            self._session.put(tm.key(vehicle_id, f"cmd/{key_name}"), payload, CMD_ENCODING)
            ev.wait(timeout_s)
            return box[0] if box else None
        finally:
            with self._lock:
                self._waiting.pop(cmd_id, None)
