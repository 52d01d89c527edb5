"""The replay guard (freshness window + id cache) and the access-control writer, without I/O."""

from __future__ import annotations

from pathlib import Path

import pytest

from offboard.io.command_guard import ReplayGuard
from offboard.io.zenoh_acl import AclError, access_control, read_users

pytestmark = pytest.mark.unit  # pure: no socket, no process


def test_fresh_commands_pass_once_and_stale_ones_report_the_clock_offset() -> None:
    g = ReplayGuard(window_s=5.0)
    assert g.check("a", 100.0, 100.0).reason == ""
    assert g.check("a", 100.0, 101.0).reason == "replayed"
    late = g.check("b", 100.0, 106.0)
    assert late.reason == "stale" and late.offset_s == pytest.approx(-6.0)
    ahead = g.check("c", 3700.0, 100.0)
    assert ahead.reason == "stale" and ahead.offset_s == pytest.approx(3600.0)
    assert g.check("nan", float("nan"), 100.0).reason == "stale"


def test_no_stamp_locks_out_a_later_fresh_command_and_ids_expire_with_their_window() -> None:
    g = ReplayGuard(window_s=5.0)
    assert g.check("x", 104.9, 100.0).reason == ""  # at the edge of the window, ahead
    assert g.check("y", 100.0, 100.0).reason == ""  # a later id with an older stamp: fine
    assert g.check("x", 104.9, 109.0).reason == "replayed"  # still fresh: still remembered
    assert g.check("x", 104.9, 110.0).reason == "stale"  # out of the window: judged by time
    assert len(g) == 0  # nothing kept past its window


def test_a_full_cache_forgets_the_soonest_expiring_id_and_counts_it() -> None:
    g = ReplayGuard(window_s=5.0, max_ids=2)
    for i, t in enumerate((100.0, 101.0, 102.0)):
        assert g.check(f"id{i}", t, 102.0).reason == ""
    assert len(g) == 2 and g.evicted == 1
    assert g.check("id2", 102.0, 102.0).reason == "replayed"


def test_the_access_control_gives_each_user_only_its_role(tmp_path: Path) -> None:
    d = tmp_path / "users.txt"
    d.write_text("ground:a\nalice:b\nuav1:c\nviewer:d\n\n")
    assert read_users(d) == ["ground", "alice", "uav1", "viewer"]
    acl = access_control(read_users(d), ("ground", "alice"), ("viewer",))
    rules = {r["id"]: r for r in acl["rules"]}
    assert rules["commands-from-alice"]["key_exprs"] == ["offboard/*/cmd/*/alice"]
    assert rules["uav1-publish"]["key_exprs"][0] == "offboard/uav1/state"
    assert "viewer-publish" not in rules and "ground-publish" not in rules
    subjects = {s["id"]: s["usernames"] for s in acl["subjects"]}
    assert subjects["readers"] == ["ground", "alice", "viewer"]
    assert subjects["operators"] == ["ground", "alice"]
    with pytest.raises(AclError, match="both as operator and as viewer"):
        access_control([], ("ground",), ("ground",))
    with pytest.raises(AclError, match="user 'a b'"):
        access_control(["a b"])
    (tmp_path / "bad.txt").write_text("nocolon\n")
    with pytest.raises(AclError, match=r"bad\.txt:1: expected user:password"):
        read_users(tmp_path / "bad.txt")
