"""Ground -> drone commands over ``offboard/<vehicle_id>/cmd/<name>/<sender>``, acknowledged on
``offboard/<vehicle_id>/ack`` (DESIGN sections 6 and 7).

Commands: ``land``, ``hold``, ``abort-mission``, ``start-mission NAME``, ``kill`` (emergency
motor stop: a forced disarm, the vehicle falls; same authentication). A command is a JSON
document (encoding ``application/json;offboard.cmd/2``)::

    {"schema": "offboard.cmd/2", "name": "start-mission", "arg": "figure8",
     "vehicle": "uav1", "id": "<32 hex>", "t_unix": <sender's clock, s>}

and its acknowledgement (``application/json;offboard.ack/1``)::

    {"schema": "offboard.ack/1", "id": ..., "name": ..., "ok": true|false, "reason": "...",
     "detail": "...", "t_unix": <vehicle's clock, s>}

Security (docs/operations/command-security.md):

- who: the sender is the authenticated Zenoh user, never a payload field. The last chunk of the
  key is the sender, and Zenoh's access control (:mod:`offboard.io.zenoh_acl`) lets only
  operators put on ``cmd/**``, each only under its own name. :class:`CommandServer` refuses to
  start on a session that does not require authentication;
- which vehicle: the payload names its target; a vehicle refuses a command for another;
- when: fresh within ``window_s`` (5 s) of the vehicle's clock, an id never seen before
  (:class:`offboard.io.command_guard.ReplayGuard`); no sequence number, so no lock-out;
- every refusal is NACKed with its reason (``malformed``, ``key-mismatch``, ``wrong-vehicle``,
  ``stale``, ``replayed``; the ack's ``detail`` says more), logged, and published as a
  ``command-rejected`` event. A document too broken to carry an id is NACKed with id ``""``.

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
import dataclasses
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
from offboard.io.command_guard import DEFAULT_WINDOW_S, ReplayGuard
from offboard.io.zenoh_link import Session

log = logging.getLogger(__name__)

COMMAND_NAMES = ("land", "hold", "abort-mission", "start-mission", "kill")
CMD_SCHEMA = "offboard.cmd/2"
ACK_SCHEMA = "offboard.ack/1"
CMD_ENCODING = "application/json;offboard.cmd/2"
ACK_ENCODING = "application/json;offboard.ack/1"
REASONS = ("malformed", "key-mismatch", "wrong-vehicle", "stale", "replayed")
_ID_RE = re.compile(r"^[0-9a-f]{32}$")
_ARG_RE = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")
_SENDER_RE = re.compile(r"^[A-Za-z0-9_-]{1,32}$")  # a Zenoh user name (offboard.io.zenoh_acl)


class CommandPathClosed(RuntimeError):
    """Raised when a command server would open on an unauthenticated session."""


class CommandError(ValueError):
    """A malformed command (the text says which field and why)."""


def _json(schema: str, obj: object, fields: tuple[str, ...]) -> bytes:
    """The compact JSON payload ``{"schema": schema, field: value, ...}`` in this order."""
    doc = {"schema": schema, **{f: getattr(obj, f) for f in fields}}
    return json.dumps(doc, separators=(",", ":")).encode()


@dataclass(frozen=True, slots=True)
class Command:
    """One command. ``sender`` is not in the payload: the vehicle reads it from the key, where
    Zenoh's access control put the authenticated user's name."""

    name: str
    arg: str = ""
    id: str = field(default_factory=lambda: uuid.uuid4().hex)
    t_unix: float = field(default_factory=time.time)
    vehicle: str = ""
    sender: str = ""

    def to_json(self) -> bytes:
        return _json(CMD_SCHEMA, self, ("name", "arg", "vehicle", "id", "t_unix"))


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
    detail: str = ""

    def to_json(self) -> bytes:
        return _json(ACK_SCHEMA, self, ("id", "name", "ok", "reason", "detail", "t_unix"))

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
                str(d["id"]),
                str(d["name"]),
                bool(d["ok"]),
                str(d["reason"]),
                float(d["t_unix"]),
                str(d.get("detail", "")),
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


def command_key(vehicle_id: str, name: str, sender: str) -> str:
    """``offboard/<vehicle_id>/cmd/<name>/<sender>``: where ``sender`` may put ``name``."""
    return tm.key(vehicle_id, f"cmd/{name}/{sender}")


def document_id(payload: bytes) -> str:
    """The well-formed ``id`` of a command document, or "" (what a NACK can answer to)."""
    try:
        d = json.loads(payload)
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError):
        return ""
    cid = d.get("id") if isinstance(d, dict) else None
    return cid if isinstance(cid, str) and _ID_RE.match(cid) else ""


def parse_command(payload: bytes) -> Command:
    """Parse and validate a command document; CommandError on any defect."""
    if len(payload) > 4096:
        raise CommandError(f"command: {len(payload)} bytes, at most 4096")
    try:
        d = json.loads(payload)
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise CommandError(f"command: bad JSON ({exc})") from exc
    if not isinstance(d, dict):
        raise CommandError("command: not a JSON object")
    if d.get("schema") != CMD_SCHEMA:
        raise CommandError(f"command: schema {d.get('schema')!r}, expected {CMD_SCHEMA!r}")
    for k in ("name", "arg", "vehicle", "id"):
        if not isinstance(d.get(k), str):
            raise CommandError(f"command: field {k!r} missing or not a string")
    t = d.get("t_unix")
    if isinstance(t, bool) or not isinstance(t, int | float) or not math.isfinite(t):
        raise CommandError("command: field 't_unix' missing or not a finite number")
    if not _ID_RE.match(d["id"]):
        raise CommandError("command: 'id' must be 32 lowercase hex digits")
    validate_command(d["name"], d["arg"])
    try:
        tm.check_vehicle_id(d["vehicle"])
    except ValueError as exc:
        raise CommandError(f"command: field 'vehicle': {exc}") from None
    return Command(d["name"], d["arg"], d["id"], float(t), d["vehicle"])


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
        window_s: float = DEFAULT_WINDOW_S,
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
        self._on_event = on_event
        self._wall = wall
        self._lock = threading.Lock()
        self.guard = ReplayGuard(window_s)
        self._tasks: set[asyncio.Future[Any]] = set()
        self.stats = CommandStats()
        self._prefix = f"{tm.ROOT}/{self.vehicle_id}/cmd/"
        self._ack_key = tm.key(self.vehicle_id, "ack")
        self._sub: Any = None

    @property
    def window_s(self) -> float:
        return self.guard.window_s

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
        parts = key[len(self._prefix) :].split("/") if key.startswith(self._prefix) else []
        key_name = parts[0] if parts else "?"
        if len(parts) != 2 or not _SENDER_RE.match(parts[1]):
            self._reject(
                document_id(payload),
                key_name,
                "malformed",
                f"key {key}: expected {self._prefix}<name>/<sender>",
            )
            return
        sender = parts[1]
        try:
            cmd = parse_command(payload)
        except CommandError as exc:
            self._reject(document_id(payload), key_name, "malformed", f"{exc} (from {sender})")
            return
        cmd = dataclasses.replace(cmd, sender=sender)
        who = f"{cmd.name} from {sender} ({cmd.id})"
        if cmd.name != key_name:
            self._reject(
                cmd.id,
                key_name,
                "key-mismatch",
                f"key says {key_name!r}, payload says {cmd.name!r}: {who}",
            )
            return
        if cmd.vehicle != self.vehicle_id:
            self._reject(
                cmd.id,
                cmd.name,
                "wrong-vehicle",
                f"for {cmd.vehicle!r}, this is {self.vehicle_id!r}: {who}",
            )
            return
        with self._lock:
            check = self.guard.check(cmd.id, cmd.t_unix, self._wall())
        if check.reason == "stale":
            self._reject(
                cmd.id,
                cmd.name,
                "stale",
                f"sender's clock {check.offset_s:+.3f} s from the vehicle's "
                f"(window +-{self.window_s:g} s): {who}",
            )
            return
        if check.reason:
            self._reject(cmd.id, cmd.name, check.reason, who)
            return
        self.stats.accepted += 1
        log.info(
            "command %s %s from %s accepted (%s, clock offset %+.3f s)",
            cmd.name,
            cmd.arg,
            sender,
            cmd.id,
            check.offset_s,
        )
        if self._loop is None:
            self._finish(cmd, self._call(cmd))
            return
        try:
            self._loop.call_soon_threadsafe(self._dispatch, cmd)
        except RuntimeError:  # the service's loop is closed: shutting down
            self._ack(Ack(cmd.id, cmd.name, False, "vehicle shutting down", self._wall()))

    def _reject(self, cmd_id: str, name: str, reason: str, detail: str) -> None:
        self.stats.rejected[reason] += 1
        log.warning("command rejected (%s): %s", reason, detail)
        if self._on_event is not None:
            self._on_event("command-rejected", f"{reason}: {detail}", "warning")
        self._ack(Ack(cmd_id, name, False, reason, self._wall(), detail))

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
    """The ground station's end: ``send`` puts a command and waits for its acknowledgement.

    The command goes out under the session's Zenoh user (the key's last chunk); ``sender`` is
    used only on a session without credentials (which no command path accepts). Each ack
    measures the vehicle's clock against this one: ``clock_offset_s`` (vehicle - ground, from
    the ack's stamp and the middle of the round trip) and ``round_trip_s``."""

    def __init__(self, session: Session, sender: str = "ground") -> None:
        auth = session.link.auth
        user = auth.user if auth is not None and auth.user is not None else sender
        if not _SENDER_RE.match(user):
            raise CommandError(f"sender {user!r}: use [A-Za-z0-9_-], 1-32 characters")
        self._session = session
        self.sender = user
        self._lock = threading.Lock()
        self._waiting: dict[str, tuple[threading.Event, list[Ack]]] = {}
        self._subs: set[str] = set()
        self.orphans: list[Ack] = []  # NACKs without an id (a document too broken to have one)
        self.clock_offset_s = math.nan
        self.round_trip_s = math.nan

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
            if not ack.id:
                self.orphans.append(ack)
        if w is not None:
            w[1].append(ack)
            w[0].set()

    def prepare(self, vehicle_id: str) -> None:
        """Subscribe to the vehicle's acks ahead of the first command."""
        self._ensure_ack_sub(vehicle_id)

    def send(
        self,
        vehicle_id: str,
        name: str,
        arg: str = "",
        timeout_s: float = 3.0,
        adjust_clock: bool = False,
    ) -> Ack | None:
        """Send a command; the Ack, or None when none came within ``timeout_s``.

        ``adjust_clock``: when the vehicle NACKs it ``stale``, send it once more stamped on the
        vehicle's clock as that NACK measured it (a new id), so that an operator whose clock is
        off can still land; ``clock_offset_s`` tells by how much."""
        validate_command(name, arg)
        tm.check_vehicle_id(vehicle_id)
        self._ensure_ack_sub(vehicle_id)
        cmd = Command(name, arg, vehicle=vehicle_id)
        ack = self.send_raw(vehicle_id, name, cmd.to_json(), cmd.id, timeout_s)
        if adjust_clock and ack is not None and ack.reason == "stale":
            again = Command(name, arg, t_unix=time.time() + self.clock_offset_s, vehicle=vehicle_id)
            log.warning(
                "%s: clock %+.3f s from this one; %s re-sent on the vehicle's clock",
                vehicle_id,
                self.clock_offset_s,
                name,
            )
            ack = self.send_raw(vehicle_id, name, again.to_json(), again.id, timeout_s)
        return ack

    def send_raw(
        self, vehicle_id: str, key_name: str, payload: bytes, cmd_id: str, timeout_s: float
    ) -> Ack | None:
        """Put an arbitrary payload on ``cmd/<key_name>/<sender>`` (tests: malformed, replayed)."""
        self._ensure_ack_sub(vehicle_id)
        ev = threading.Event()
        box: list[Ack] = []
        with self._lock:
            self._waiting[cmd_id] = (ev, box)
        try:
            t0 = time.time()
            self._session.put(command_key(vehicle_id, key_name, self.sender), payload, CMD_ENCODING)
            ev.wait(timeout_s)
            if not box:
                return None
            t1 = time.time()
            self.round_trip_s = t1 - t0
            self.clock_offset_s = box[0].t_unix - 0.5 * (t0 + t1)
            return box[0]
        finally:
            with self._lock:
                self._waiting.pop(cmd_id, None)
