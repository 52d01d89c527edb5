"""Zenoh access control for offboard: who may put and subscribe to what, by authenticated user.

Roles (a user is the name before ``:`` in the usrpwd dictionary):

- an **operator** (``ground`` by default) subscribes to every vehicle's telemetry and acks and
  puts commands, but only on ``offboard/<vehicle>/cmd/<name>/<operator>``: the last chunk of a
  command's key is its sender, and Zenoh lets no one put under another user's name;
- a **viewer** subscribes to telemetry and acks, and puts nothing;
- every other user is a **vehicle** whose id is its user name: it puts only on its own
  telemetry keys (``offboard/<user>/state`` ... ``ack``) and subscribes only to its own
  commands (``offboard/<user>/cmd/**``).

Zenoh's access control has no ``${username}`` substitution, so the rules are per user; this
module writes them (:func:`access_control`) for a flight service's peer session (built from its
dictionary, :mod:`offboard.io.zenoh_link`) and for the router (``deploy/zenoh/router.json5``):

    python -m offboard.io.zenoh_acl deploy/zenoh/users.txt.example --operator ground

prints the ``access_control`` block for a dictionary. Pure: no sockets.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

ROOT = "offboard"
# the telemetry streams (offboard.io.telemetry.STREAMS) and the command acknowledgement
PUBLISHED = ("state", "setpoint", "observer", "health", "events", "ack")
DEFAULT_OPERATORS = ("ground",)
_USER_RE = re.compile(r"^[A-Za-z0-9_-]{1,32}$")


class AclError(ValueError):
    """A user name or role that cannot be written as a rule (names which and why)."""


def read_users(dictionary: str | Path) -> list[str]:
    """The user names of a usrpwd dictionary (one ``user:password`` a line), in file order."""
    p = Path(dictionary)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise AclError(f"{p}: cannot read: {exc.strerror}") from exc
    users: list[str] = []
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        user, sep, _pw = line.partition(":")
        if not sep:
            raise AclError(f"{p}:{n}: expected user:password")
        if user.strip() not in users:
            users.append(user.strip())
    return users


def _check(users: Iterable[str], what: str) -> None:
    for u in users:
        if not _USER_RE.match(u):
            raise AclError(f"{what} {u!r}: a user name must match [A-Za-z0-9_-]{{1,32}}")


def _rule(rid: str, messages: list[str], flow: str, keys: list[str]) -> dict[str, Any]:
    return {
        "id": rid,
        "messages": messages,
        "flows": [flow],
        "permission": "allow",
        "key_exprs": keys,
    }


def access_control(
    users: Sequence[str],
    operators: Sequence[str] = DEFAULT_OPERATORS,
    viewers: Sequence[str] = (),
) -> dict[str, Any]:
    """The ``access_control`` configuration (default deny) for ``users`` in their roles."""
    _check(users, "user")
    _check(operators, "operator")
    _check(viewers, "viewer")
    both = set(operators) & set(viewers)
    if both:
        raise AclError(f"user(s) {sorted(both)} listed both as operator and as viewer")
    everyone = list(dict.fromkeys([*users, *operators, *viewers]))
    readers = [u for u in everyone if u in operators or u in viewers]
    vehicles = [u for u in everyone if u not in readers]
    all_published = [f"{ROOT}/*/{s}" for s in PUBLISHED]
    rules = []
    subjects = []
    policies = []
    if readers:
        # a reader's subscription comes in, the telemetry goes out to it
        rules += [
            _rule("read-telemetry-sub", ["declare_subscriber"], "ingress", all_published),
            _rule("read-telemetry-put", ["put"], "egress", all_published),
        ]
        subjects.append({"id": "readers", "usernames": readers})
        policies.append(
            {"rules": ["read-telemetry-sub", "read-telemetry-put"], "subjects": ["readers"]}
        )
    ops = [u for u in everyone if u in operators]
    if ops:
        # a vehicle peer announces its command subscriber to the operators it serves
        rules.append(
            _rule("commands-sub-out", ["declare_subscriber"], "egress", [f"{ROOT}/*/cmd/**"])
        )
        subjects.append({"id": "operators", "usernames": ops})
        policies.append({"rules": ["commands-sub-out"], "subjects": ["operators"]})
    for u in ops:
        rid = f"commands-from-{u}"
        rules.append(_rule(rid, ["put"], "ingress", [f"{ROOT}/*/cmd/*/{u}"]))
        subjects.append({"id": f"user-{u}", "usernames": [u]})
        policies.append({"rules": [rid], "subjects": [f"user-{u}"]})
    for v in vehicles:
        own = [f"{ROOT}/{v}/{s}" for s in PUBLISHED]
        cmds = [f"{ROOT}/{v}/cmd/**"]
        ids = [f"{v}-publish", f"{v}-announce", f"{v}-commands-sub", f"{v}-commands-put"]
        rules += [
            _rule(ids[0], ["put"], "ingress", own),
            # the readers' subscriptions (offboard/*/state ...) reach the vehicle, so that its
            # puts are routed; a declaration carries no data
            _rule(ids[1], ["declare_subscriber"], "egress", all_published),
            _rule(ids[2], ["declare_subscriber"], "ingress", cmds),
            _rule(ids[3], ["put"], "egress", cmds),
        ]
        subjects.append({"id": f"user-{v}", "usernames": [v]})
        policies.append({"rules": ids, "subjects": [f"user-{v}"]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m offboard.io.zenoh_acl",
        description="print the access_control block of a zenoh config for a usrpwd dictionary",
    )
    ap.add_argument("dictionary", help="usrpwd dictionary (one user:password a line)")
    ap.add_argument(
        "--operator", action="append", help="operator user (repeatable; default ground)"
    )
    ap.add_argument("--viewer", action="append", default=[], help="view-only user (repeatable)")
    a = ap.parse_args(argv)
    try:
        acl = access_control(
            read_users(a.dictionary), tuple(a.operator or DEFAULT_OPERATORS), tuple(a.viewer)
        )
    except AclError as exc:
        print(f"zenoh_acl: {exc}", file=sys.stderr)
        return 2
    print(json.dumps({"access_control": acl}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
