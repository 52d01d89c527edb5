"""``offboard ground``: the ground station.

    offboard ground [--connect EP ...] [--vehicle ID|all] [--record FILE] [--web PORT]
                    [--foxglove PORT]
    offboard ground replay FILE [--speed X] [--publish EP] [--web PORT] [--foxglove PORT]
    offboard ground send COMMAND [NAME] --vehicle ID --auth FILE [--connect EP]
    offboard ground send kill --yes --vehicle ID --auth FILE     (emergency motor stop)
    offboard ground feed [--listen EP] [--vehicles N] [--accept-commands DICT] [--operator USER]

``feed`` runs simulated vehicles that publish telemetry (no flight service needed). Endpoints
default to ``tcp/127.0.0.1:7447`` (DESIGN section 6); multicast scouting stays off.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

from offboard.app import args as checks
from offboard.io.zenoh_link import (
    DEFAULT_ENDPOINT,
    LinkConfig,
    LinkConfigError,
    ZenohAuth,
)

ACTIONS = ("live", "replay", "send", "feed")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "action",
        nargs="?",
        default="live",
        choices=ACTIONS,
        help="live (default), replay FILE, send COMMAND [NAME], feed",
    )
    p.add_argument("args", nargs="*", help="FILE for replay; COMMAND [NAME] for send")
    p.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help=f"vehicle or router endpoint (repeatable; default {DEFAULT_ENDPOINT})",
    )
    mode = "peer (default: connect to the vehicles) or client of a zenohd router"
    p.add_argument("--mode", choices=("peer", "client"), default="peer", help=mode)
    p.add_argument("--vehicle", default="all", help="vehicle id, or 'all' (default)")
    p.add_argument(
        "--record", type=checks.out_file(), metavar="FILE", help="record to an MCAP file (Foxglove)"
    )
    p.add_argument(
        "--web", type=checks.port(), metavar="PORT", help="serve the dashboard on 127.0.0.1:PORT"
    )
    p.add_argument("--web-host", default="127.0.0.1", help="address the dashboard binds to")
    foxglove = "serve Foxglove's WebSocket here"
    p.add_argument("--foxglove", type=checks.port(), metavar="PORT", help=foxglove)
    p.add_argument("--no-view", action="store_true", help="no terminal view")
    p.add_argument("--duration", type=checks.duration_s(1e7), help="stop after this many seconds")
    p.add_argument("--auth", metavar="FILE", help="Zenoh credentials (YAML user/password)")
    p.add_argument("--zenoh-config", metavar="FILE", help="a zenoh JSON5 config to start from")
    p.add_argument(
        "--speed",
        type=checks.real(ge=0.0, le=1000.0),
        default=1.0,
        help="replay speed (0: as fast as possible)",
    )
    p.add_argument("--publish", metavar="ENDPOINT", help="replay: re-publish, listening here")
    p.add_argument("--listen", default=DEFAULT_ENDPOINT, help="feed: endpoint to listen on")
    p.add_argument(
        "--vehicles", type=checks.count(1, 64), default=1, help="feed: number of simulated vehicles"
    )
    p.add_argument(
        "--accept-commands",
        metavar="DICT",
        help="feed: require auth with this dictionary and answer commands",
    )
    p.add_argument(
        "--operator",
        action="append",
        metavar="USER",
        help="feed: a user of the dictionary who may send commands (repeatable; default ground)",
    )
    p.add_argument(
        "--timeout",
        type=checks.real(gt=0.0, le=3600.0, unit="s"),
        help="send: seconds to wait for the ack (default 3; kill 10: acknowledged once PX4 "
        "reports disarmed, retried through pymavlink if MAVSDK fails)",
    )
    p.add_argument(
        "--yes",
        action="store_true",
        help="send kill: confirm the emergency motor stop (the vehicle falls)",
    )


def _auth(args: argparse.Namespace) -> ZenohAuth | None:
    return ZenohAuth.from_file(args.auth) if args.auth else None


def _link(args: argparse.Namespace) -> LinkConfig:
    eps = tuple(args.connect or [DEFAULT_ENDPOINT])
    zc = Path(args.zenoh_config) if args.zenoh_config else None
    return LinkConfig(mode=args.mode, connect=eps, auth=_auth(args), config_file=zc)


def _stop_event(duration: float | None) -> threading.Event:
    stop = threading.Event()

    def handler(_sig: int, _frm: Any) -> None:
        stop.set()

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, handler)
    if duration is not None:
        t = threading.Timer(duration, stop.set)
        t.daemon = True
        t.start()
    return stop


def run_view(
    station: Any,
    stop: threading.Event,
    view: bool,
    web_port: int | None,
    web_host: str,
    header: str = "",
    worker: threading.Thread | None = None,
) -> None:
    """Terminal view (5 Hz, in place when stdout is a terminal) and the web dashboard."""
    from offboard.app.ground.view import frame, render
    from offboard.app.ground.web import Dashboard

    dash = Dashboard(station.snapshot, web_port, web_host).start() if web_port is not None else None
    if dash is not None:
        print(f"dashboard: {dash.url}", file=sys.stderr, flush=True)
    tty = sys.stdout.isatty()
    last_plain = 0.0
    try:
        while not stop.wait(0.2):
            if worker is not None and not worker.is_alive():
                break
            if not view:
                continue
            lines = render(station.snapshot(), header)
            if tty:
                sys.stdout.write(frame(lines))
                sys.stdout.flush()
            elif time.monotonic() - last_plain >= 1.0:
                last_plain = time.monotonic()
                print("\n".join(lines), flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        if dash is not None:
            dash.close()


def run_live(args: argparse.Namespace) -> int:
    from offboard.app.ground.foxglove_live import serve_station
    from offboard.app.ground.station import GroundStation

    station = GroundStation(_link(args), args.vehicle, args.record)
    fox = serve_station(station, args.foxglove, args.web_host)
    station.start()
    stop = _stop_event(args.duration)
    header = f"connect {' '.join(station.link.connect)}" if station.link else ""
    try:
        run_view(station, stop, not args.no_view, args.web, args.web_host, header)
    finally:
        station.close()
        if fox is not None:
            fox.close()
    if args.record:
        n = station.recorder.count if station.recorder else 0
        print(f"recorded {n} messages to {args.record}", file=sys.stderr)
    return 0


def run_replay(args: argparse.Namespace) -> int:
    from offboard.app.ground.recorder import RecordingError
    from offboard.app.ground.replay import replay, republish
    from offboard.app.ground.station import GroundStation
    from offboard.io.zenoh_link import open_session, service_link

    if len(args.args) != 1:
        print("offboard ground replay: give one recording FILE", file=sys.stderr)
        return 2
    from offboard.app.ground.foxglove_live import serve_station

    station = GroundStation(None, args.vehicle)
    fox = serve_station(station, args.foxglove, args.web_host)
    session = open_session(service_link(args.publish, _auth(args))) if args.publish else None
    sinks = (republish(session),) if session is not None else ()
    stop = _stop_event(args.duration)
    result: dict[str, Any] = {}

    def work() -> None:
        try:
            result["n"] = replay(args.args[0], station, sinks, args.speed, stop)
        except RecordingError as exc:
            result["error"] = str(exc)

    th = threading.Thread(target=work, name="replay", daemon=True)
    th.start()
    try:
        run_view(
            station,
            stop,
            not args.no_view,
            args.web,
            args.web_host,
            f"replay {args.args[0]}",
            worker=th,
        )
        th.join(timeout=1.0)
    finally:
        stop.set()
        if session is not None:
            session.close()
        if fox is not None:
            fox.close()
    if "error" in result:
        print(f"offboard ground replay: {result['error']}", file=sys.stderr)
        return 1
    print(f"replayed {result.get('n', 0)} messages", file=sys.stderr)
    return 0


def run_send(args: argparse.Namespace) -> int:
    from offboard.io.commands import CommandClient, CommandError
    from offboard.io.zenoh_link import open_session

    if not args.args:
        print(
            "offboard ground send: give a COMMAND (land, hold, abort-mission, start-mission NAME,"
            " kill --yes)",
            file=sys.stderr,
        )
        return 2
    if args.vehicle == "all":
        print("offboard ground send: name one --vehicle", file=sys.stderr)
        return 2
    name, arg = args.args[0], " ".join(args.args[1:])
    if name == "kill" and not args.yes:
        print(
            "offboard ground send kill: stops the motors in flight (the vehicle falls); "
            "add --yes to confirm",
            file=sys.stderr,
        )
        return 2
    if args.timeout is None:
        args.timeout = 10.0 if name == "kill" else 3.0
    link = _link(args)
    with open_session(link) as session:
        client = CommandClient(session)
        try:
            client.prepare(args.vehicle)
            time.sleep(0.3)  # let the ack subscription reach the vehicle
            ack = client.send(args.vehicle, name, arg, timeout_s=args.timeout, adjust_clock=True)
        except CommandError as exc:
            print(f"offboard ground send: {exc}", file=sys.stderr)
            return 2
    if ack is None:
        print(
            f"{args.vehicle}: no acknowledgement within {args.timeout} s (not connected, not "
            "authenticated, or no command path on the vehicle)",
            file=sys.stderr,
        )
        return 1
    print(f"{args.vehicle}: {name} {'accepted' if ack.ok else 'REFUSED'} {ack.reason}".rstrip())
    if ack.detail:
        print(f"  {ack.detail}")
    off = client.clock_offset_s
    if abs(off) > 1.0:  # the vehicle judges freshness against its own clock (+-5 s)
        print(
            f"warning: {args.vehicle}'s clock is {off:+.2f} s from this one (round trip "
            f"{client.round_trip_s * 1e3:.0f} ms; a stale command is re-sent once on the "
            "vehicle's clock): synchronise the clocks (NTP)",
            file=sys.stderr,
        )
    return 0 if ack.ok else 1


def run_feed(args: argparse.Namespace) -> int:
    from offboard.app.ground.feeder import SimulatedFlight, feed
    from offboard.io.commands import CommandServer, Verdict
    from offboard.io.telemetry_pub import TelemetryPublisher
    from offboard.io.zenoh_link import open_session, service_link

    auth = _auth(args)
    if args.accept_commands:
        auth = ZenohAuth(
            auth.user if auth else None,
            auth.password if auth else None,
            Path(args.accept_commands),
            operators=tuple(args.operator or ("ground",)),
        )
    session = open_session(service_link(args.listen, auth))
    ids = (
        [args.vehicle]
        if args.vehicle != "all" and args.vehicles == 1
        else [f"uav{i + 1}" for i in range(args.vehicles)]
    )
    stop = _stop_event(args.duration)
    pubs = [TelemetryPublisher(session, vid).start() for vid in ids]
    servers = []
    if args.accept_commands:
        for vid, pub in zip(ids, pubs):

            def handler(cmd: Any, pub: Any = pub) -> Verdict:
                pub.event("mode", f"command {cmd.name} {cmd.arg}".strip())
                return Verdict(True, f"simulated vehicle: {cmd.name}")

            servers.append(CommandServer(session, vid, handler, on_event=pub.event).start())
    threads = [
        threading.Thread(
            target=feed,
            args=(
                pub,
                args.duration or 1e9,
                100.0,
                SimulatedFlight(phase=2.1 * i, centre=(0.0, 0.0, 0.3 * i)),
                stop,
            ),
            daemon=True,
        )
        for i, pub in enumerate(pubs)
    ]
    for th in threads:
        th.start()
    print(f"feeding {', '.join(ids)} on {args.listen}", file=sys.stderr, flush=True)
    try:
        while not stop.wait(0.5):
            if not any(th.is_alive() for th in threads):
                break
    except KeyboardInterrupt:
        pass
    finally:
        stop.set()
        for th in threads:
            th.join(timeout=2.0)
        for s in servers:
            s.close()
        for pub in pubs:
            pub.close()
        session.close()
    return 0


def run(args: argparse.Namespace) -> int:
    try:
        return {"live": run_live, "replay": run_replay, "send": run_send, "feed": run_feed}[
            args.action
        ](args)
    except LinkConfigError as exc:
        print(f"offboard ground: {exc}", file=sys.stderr)
        return 2
