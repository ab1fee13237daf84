"""Only the ground station commands the swarm: `swarm up` turns on user/password
authentication and a default-deny access-control list (zenoh's, applied by the router), and
a rogue process on the same machine tries what it can (tests/rogue.py). Real processes, a
real router on 127.0.0.1, lockstep: a rogue that changed anything would change the final
positions, so the tests ask for the batch run's to 1e-9.

* no credentials, or a wrong password: the router refuses the session; the credential
  files are 0600 in a 0700 folder;
* an agent's credentials (an id the run has credentials for but does not fly): an order on
  the ground station's key reaches no world (the run's orders stay empty), a command on
  another agent's key, the world's clock and the generic join key are denied;
* the same rogue flooding every key it may use (its own commands, heartbeats,
  acknowledgements and join requests) at full rate while a 12-agent ring forms: the ring
  is exactly the one without the flood.
"""

import dataclasses
import json
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from swarm.up import free_endpoint
from swarm_protocol.access import read_credential
from swarm_protocol.zenoh_bus import Auth, BusError, ZenohBus
from tests.runtime_util import batch_json, rel_diff, swarm_up

RING = ["agents.n=12", "t_end=6.0", "control.dt=0.04"]
ROGUE = Path(__file__).with_name("rogue.py")


def test_credentials_are_private_and_a_session_without_them_is_refused(tmp_path):
    endpoint = free_endpoint()
    seen = {}

    def on_start(procs):
        folder = procs.run_dir / "credentials"
        seen["folder"] = stat.S_IMODE(folder.stat().st_mode)
        seen["modes"] = {p.name: stat.S_IMODE(p.stat().st_mode) for p in folder.iterdir()}
        gs = read_credential(folder / "gs")
        for who, auth in (("none", None),
                          ("wrong", Auth(dataclasses.replace(gs, password="guess")))):
            try:
                ZenohBus(endpoint, retry=1.0, auth=auth).close()
                seen[who] = "connected"
            except BusError as exc:
                seen[who] = str(exc)
        ZenohBus(endpoint, retry=5.0, auth=Auth(gs)).close()  # the right one works
        seen["right"] = True

    got = swarm_up("fig4_14_ring", ["agents.n=3", "t_end=2.0", "control.dt=0.04"], tmp_path,
                   connect=endpoint, on_start=on_start)
    assert got["n"] == 3 and seen["right"]
    assert seen["folder"] == 0o700
    assert {m for n, m in seen["modes"].items() if n != "acl.json"} == {0o600}
    assert "Unable to connect" in seen["none"]
    assert "as gs" in seen["wrong"] and "Unable to connect" in seen["wrong"]


def _rogue(endpoint, run_dir, *args):
    return subprocess.Popen([sys.executable, str(ROGUE), endpoint,
                             str(run_dir / "credentials" / "agent-12"), *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=ROGUE.parents[1])


def _with_rogue(tmp_path, *args):
    endpoint, rogue = free_endpoint(), {}

    def on_start(procs):
        rogue["p"] = _rogue(endpoint, procs.run_dir, *args)

    got = swarm_up("fig4_14_ring", RING, tmp_path, connect=endpoint, on_start=on_start)
    out, err = rogue["p"].communicate(timeout=60)
    assert rogue["p"].returncode == 0, err
    return got, json.loads(out)


def test_an_agents_credentials_can_neither_command_the_swarm_nor_impersonate(tmp_path):
    """The rogue holds agent 12's credentials (the run has them: room for the console's
    add) and puts, 20 times each: an order `set mu=5` on gs/cmd, a 50 N command on agent
    0's key, the world's clock, a join on the generic key. None gets through: no order
    reached the world, nothing was counted as a bad message (nothing arrived), and the ring
    is the batch run's."""
    got, said = _with_rogue(tmp_path, "probe")
    assert len(said["tried"]) == 4
    assert got["runtime"]["orders"] == [] and got["runtime"]["bad_messages"] == 0
    assert len(got["stages"]) == 1  # no formation change
    ref = batch_json("fig4_14_ring", RING)
    assert rel_diff(got["final"]["positions"], ref["final"]["positions"]) <= 1e-9


def test_a_flood_on_the_keys_a_rogue_may_use_changes_nothing(tmp_path):
    """The rogue floods agent 12's keys (commands, heartbeats, acknowledgements, joins
    with fresh nonces) at full rate for 8 s, through the whole 12-agent lockstep run. The
    world listens only to the agents it expects, so the router drops the flood: the ring
    is the batch run's to 1e-9, and the world counted nothing from it."""
    got, said = _with_rogue(tmp_path, "flood", "8")
    assert said["puts"] > 10_000
    assert got["runtime"]["bad_messages"] == 0 and got["n"] == 12
    ref = batch_json("fig4_14_ring", RING)
    assert rel_diff(got["final"]["positions"], ref["final"]["positions"]) <= 1e-9


def test_tls_and_mutual_tls_carry_the_run_and_refuse_a_client_without_them(tmp_path):
    """`swarm up --tls` (certificates made for the run: a CA, the router's, one client's):
    every link is tls/, the run equals the batch run; a client that does not trust the
    run's CA cannot connect. With --mtls, a client without a certificate cannot either."""
    over = ["agents.n=3", "t_end=2.0", "control.dt=0.04"]
    ref = batch_json("fig4_14_ring", over)
    for mtls in (False, True):
        endpoint, seen = free_endpoint(), {}
        tls_ep = endpoint.replace("tcp/", "tls/")

        def on_start(procs, seen=seen, tls_ep=tls_ep, mtls=mtls):
            tls = procs.run_dir / "tls"
            gs = read_credential(procs.run_dir / "credentials" / "gs")
            ca = Auth(gs, ca=str(tls / "ca.pem"))
            tries = {"no CA": Auth(gs), "CA": ca}
            if mtls:
                tries["client cert"] = dataclasses.replace(
                    ca, cert=str(tls / "client.pem"), key=str(tls / "client.key"), mtls=True)
            for who, auth in tries.items():
                try:
                    ZenohBus(tls_ep, retry=2.0, auth=auth).close()
                    seen[who] = "connected"
                except BusError:
                    seen[who] = "refused"

        run = tmp_path / ("mtls" if mtls else "tls")
        got = swarm_up("fig4_14_ring", over, run, connect=endpoint, on_start=on_start,
                       tls=True, mtls=mtls)
        assert rel_diff(got["final"]["positions"], ref["final"]["positions"]) <= 1e-9
        assert "tls/127.0.0.1" in (run / "run" / "router.log").read_text()
        assert seen["no CA"] == "refused"
        assert seen["CA"] == ("refused" if mtls else "connected")
        if mtls:
            assert seen["client cert"] == "connected"


def test_the_access_list_gives_each_role_only_its_own_keys():
    from swarm_protocol.access import acl
    from swarm_protocol.keys import Keys

    k = Keys("s1")
    table = acl(k, range(3))
    assert table["enabled"] and table["default_permission"] == "deny"
    rules = {r["id"]: r for r in table["rules"]}
    assert rules["agent-1:put"]["key_exprs"] == [k.join_as(1), k.cmd(1), k.ack(1),
                                                 k.heartbeat(1)]
    assert rules["agent-1:token"]["key_exprs"] == [k.alive("agent", 1)]
    assert k.gs_cmd in rules["gs:put"]["key_exprs"]
    puts = {u: rules[f"{u}:put"]["key_exprs"] for u in ("world", "agent-0", "agent-2")}
    assert all(k.gs_cmd not in v for v in puts.values())  # only the ground station orders
    # the launcher (or a host's supervisor) puts only which agents it started
    assert rules["launcher:put"]["key_exprs"] == [k.supervisor("*")]
    assert all(r["permission"] == "allow" for r in table["rules"])
    assert {p["subjects"][0] for p in table["policies"]} == {
        "world", "gs", "launcher", "agent-0", "agent-1", "agent-2"}


@pytest.mark.parametrize(("text", "why"), [("", "expected one line user:password"),
                                           ("gs", "expected one line user:password"),
                                           ("gs:", "expected one line user:password")])
def test_a_bad_credential_file_is_one_line_naming_it(tmp_path, text, why):
    from swarm_protocol.access import AccessError

    f = tmp_path / "cred"
    f.write_text(text)
    with pytest.raises(AccessError, match=f"--auth {f}: {why}"):
        read_credential(f)
    with pytest.raises(AccessError, match="No such file"):
        read_credential(tmp_path / "missing")


def test_the_users_own_credentials_are_used_and_checked(tmp_path):
    """`swarm up --credentials DIR`: an earlier run's folder serves again (the same
    passwords); one whose file disagrees with its users dictionary is one line."""
    over = ["agents.n=2", "t_end=1.0", "control.dt=0.04"]
    first = swarm_up("fig4_14_ring", over, tmp_path / "a")
    folder = tmp_path / "a" / "run" / "credentials"
    again = swarm_up("fig4_14_ring", over, tmp_path / "b", credentials=folder)
    assert again["final"]["positions"] == first["final"]["positions"]
    assert not (tmp_path / "b" / "run" / "credentials").exists()
    (folder / "agent-1").write_text("agent-1:not-it\n")
    from swarm.up import UpError
    from swarm_protocol.access import AccessError

    with pytest.raises((UpError, AccessError), match="agent-1: not the password"):
        swarm_up("fig4_14_ring", over, tmp_path / "c", credentials=folder)
