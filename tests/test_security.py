"""Only the ground station commands the swarm: `swarm up` turns on user/password
authentication and a default-deny access-control list (zenoh's, applied by the router), and
a rogue process on the same machine tries what it can (tests/rogue.py), once the world's
clock ticks. Real processes, a real router on 127.0.0.1, lockstep: a rogue that changed
anything would change the final positions, so the tests ask for the batch run's to 1e-9.
Each test names the mutation it was checked against (the protection removed on purpose,
the test seen to fail).

* no credentials, or a wrong password: the router refuses the session; the credential
  files are 0600 in a 0700 folder (mutation: auth off);
* an agent's credentials, a flown agent's or an unflown one's: an order on the ground
  station's key reaches no world, a command on another agent's key, the world's clock and
  the generic join key are denied (mutation: ACL widened); the same rogue with access
  control off reaches its targets (the positive control);
* a storm on the keys a flown agent may not use and a flood on every key an unflown one
  may use, at full rate while a 12-agent ring forms: the ring is exactly the one without
  them (mutation: ACL widened).
"""

import dataclasses
import json
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from swarm.up import free_endpoint
from swarm_protocol.access import agent_user, read_credential
from swarm_protocol.zenoh_bus import Auth, BusError, ZenohBus
from tests.runtime_util import batch_json, rel_diff, swarm_up

RING = ["agents.n=12", "t_end=6.0", "control.dt=0.04"]
ROGUE = Path(__file__).with_name("rogue.py")


def test_credentials_are_private_and_a_session_without_them_is_refused(tmp_path):
    """The router refuses a session without credentials and one with a wrong password; the
    right one connects (the positive control). Checked against the mutation "auth off"
    (the router started without --users and the ACL): the run cannot start, as zenoh's
    router refuses a client that offers credentials it does not check, and the test
    fails."""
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
    for a in range(3):  # each agent hid the folder once it had read its own file
        log = (tmp_path / "run" / f"agent-{a}.log").read_text()
        assert "credentials hidden from this process (Landlock" in log, log
    assert seen["folder"] == 0o700
    assert {m for n, m in seen["modes"].items() if n != "acl.json"} == {0o600}
    assert "Unable to connect" in seen["none"]
    assert "as gs" in seen["wrong"] and "Unable to connect" in seen["wrong"]


def _swarm(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "swarm", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, cwd=ROGUE.parents[1])


def _router_from(config: Path, log: Path) -> subprocess.Popen:
    """`swarm router --config FILE`, once it listens."""
    import time

    proc = subprocess.Popen([sys.executable, "-m", "swarm", "router", "--config", str(config)],
                            stderr=log.open("w"), cwd=ROGUE.parents[1])
    deadline = time.monotonic() + 60
    while "listening on" not in log.read_text():
        assert proc.poll() is None and time.monotonic() < deadline, log.read_text()
        time.sleep(0.1)
    return proc


def test_the_router_runs_from_the_file_zenohd_would(tmp_path):
    """`swarm router --write-config FILE` writes the configuration its flags give (0600: a
    zenoh configuration file, zenohd's format) and `swarm router --config FILE` runs it,
    as zenohd --config does in compose.yaml (swarm up runs its router so too, so every run
    of this file goes through one). From the file made with the credentials, a session
    without them is refused and the world's is taken; the positive control: from a file
    made without them, the same session connects. Mistakes are one line."""
    folder = tmp_path / "c"
    assert _swarm("credentials", "make", folder, "--agents", "1").returncode == 0
    results = {}
    for name, flags in (("guarded", ["--credentials", folder]), ("open", [])):
        endpoint = free_endpoint()
        config = tmp_path / f"{name}.json5"
        made = _swarm("router", "--listen", endpoint, *flags, "--write-config", config)
        assert made.returncode == 0, made.stderr
        assert stat.S_IMODE(config.stat().st_mode) == 0o600
        proc = _router_from(config, tmp_path / f"{name}.log")
        try:
            assert f"listening on {endpoint} ({config})" in (tmp_path / f"{name}.log").read_text()
            try:
                ZenohBus(endpoint, retry=1.0).close()
                results[name] = "connected"
            except BusError as exc:
                results[name] = str(exc)
            if name == "guarded":
                ZenohBus(endpoint, retry=5.0, auth=Auth(read_credential(folder / "world"))
                         ).close()
        finally:
            proc.terminate()
            proc.wait(30)
    assert "Unable to connect" in results["guarded"] and results["open"] == "connected"

    client = tmp_path / "client.json5"
    client.write_text(json.dumps({"mode": "client"}))
    (tmp_path / "bad.json5").write_text("{mode: ")
    for args, words in (
            (["--config", tmp_path / "open.json5", "--listen", "tcp/127.0.0.1:1"],
             "--config: the file is the whole configuration: drop --listen"),
            (["--config", tmp_path / "none.json5"], f"--config {tmp_path / 'none.json5'}: "),
            (["--config", tmp_path / "bad.json5"], f"--config {tmp_path / 'bad.json5'}: "),
            (["--config", client], "mode is 'client', not \"router\""),
            (["--write-config", tmp_path / "no" / "such.json5"], "--write-config")):
        r = _swarm("router", *args)
        assert r.returncode == 2 and words in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


PEEK = """
import argparse, sys
from swarm_protocol.zenoh_bus import auth_from_args
args = argparse.Namespace(auth=None, credentials=sys.argv[1], auth_user="agent", id=0)
auth = auth_from_args(args, confine=print if sys.argv[2] == "confine" else None)
assert auth.credential.user == "agent-0"
try:
    print("read", open(sys.argv[1] + "/gs").read().strip())
except PermissionError as exc:
    print("refused", exc.errno)
"""


@pytest.mark.parametrize("confine", [True, False], ids=["confined", "positive control"])
def test_an_agent_cannot_read_the_ground_stations_credential(tmp_path, confine):
    """An agent's start, as its own process: it reads its own file from a credentials
    folder made by `swarm credentials make`, then (what `swarm agent` does) hides the
    folder from itself. Opening the ground station's file then fails with EACCES. The
    positive control, the same process without hiding: it reads the password. Checked
    against the mutation "hide is a no-op" (swarm_protocol/confine.hide returning at
    once): the confined case reads it and fails. Landlock needs Linux 5.13 or later; where
    it is missing the test is skipped with the reason."""
    folder = tmp_path / "credentials"
    subprocess.run([sys.executable, "-m", "swarm", "credentials", "make", str(folder),
                    "--agents", "2"], check=True, capture_output=True, timeout=60)
    probe = subprocess.run([sys.executable, "-c", PEEK, str(folder),
                            "confine" if confine else "no"], capture_output=True, text=True,
                           timeout=60, cwd=ROGUE.parents[1])
    assert probe.returncode == 0, probe.stderr
    if "not hidden" in probe.stdout:
        pytest.skip(probe.stdout.strip())
    gs = read_credential(folder / "gs")
    if confine:
        assert "hidden from this process" in probe.stdout
        assert "refused 13" in probe.stdout and gs.password not in probe.stdout
    else:
        assert f"read gs:{gs.password}" in probe.stdout


def _rogue(endpoint, run_dir, who, *args):
    """tests/rogue.py as its own process with agent ``who``'s credentials of the run in
    ``run_dir`` (none when the run has no access control: it poses as that agent)."""
    cred = run_dir / "credentials" / agent_user(who)
    return subprocess.Popen([sys.executable, str(ROGUE), endpoint,
                             str(cred) if cred.exists() else f"none:{who}", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=ROGUE.parents[1])


def _with_rogues(tmp_path, rogues, auth=True):
    """The 12-agent ring under `swarm up` with rogues (agent id, mode, args...) started
    with it; each waits for the world's first tick before it acts. The run's JSON and
    what each rogue said."""
    endpoint, started = free_endpoint(), []

    def on_start(procs):
        started.extend(_rogue(endpoint, procs.run_dir, who, *args) for who, *args in rogues)

    got = swarm_up("fig4_14_ring", RING, tmp_path, connect=endpoint, on_start=on_start,
                   auth=auth)
    said = []
    for p in started:
        out, err = p.communicate(timeout=60)
        assert p.returncode == 0, err
        said.append(json.loads(out))
        assert said[-1]["ticks"][1] > said[-1]["ticks"][0]  # the world ran while it tried
    return got, said


FOREIGN = 4  # the rogue's targets: gs/cmd, another agent's cmd, the clock, the join key


@pytest.mark.parametrize("who", [0, 12], ids=["flown agent 0", "unflown agent 12"])
def test_an_agents_credentials_can_neither_command_the_swarm_nor_impersonate(tmp_path, who):
    """A rogue with an agent's credentials (agent 0's, flown by the run; or agent 12's,
    which the run has for the console's add) waits for the world's first tick, then puts
    20 times each: an order `set mu=5` (forced) on gs/cmd, a 50 N command for the tick now
    on another agent's key, the world's clock, a join on the generic key. None gets
    through: no order reached the world, nothing was counted as a bad message (nothing
    arrived), and the ring is the batch run's to 1e-9. Checked against the mutation "ACL
    widened" (swarm_protocol/access.py letting agents put on gs/cmd, agent/*/cmd,
    world/tick, world/join): the order reaches the world and the test fails. The positive
    control is the next test."""
    got, (said,) = _with_rogues(tmp_path, [(who, "probe")])
    assert len(said["tried"]) == FOREIGN and said["puts"] == 20 * FOREIGN
    assert got["runtime"]["orders"] == [] and got["runtime"]["bad_messages"] == 0
    assert len(got["stages"]) == 1  # no formation change
    ref = batch_json("fig4_14_ring", RING)
    assert rel_diff(got["final"]["positions"], ref["final"]["positions"]) <= 1e-9


def test_the_same_rogue_reaches_its_targets_when_access_control_is_off(tmp_path):
    """The positive control for the test above: the same rogue posing as agent 0, in the
    same run with `swarm up --no-auth` (no authentication, no access control). Its order
    reaches the world (the run's orders have it, from origin "rogue") and the ring is no
    longer the batch run's: the probe reaches its targets, so its silence above is the
    router's doing."""
    got, (said,) = _with_rogues(tmp_path, [(0, "probe")], auth=False)
    assert said["puts"] == 20 * FOREIGN
    assert any(o.get("origin") == "rogue" or "set mu=5" in o.get("text", "")
               for o in got["runtime"]["orders"]), got["runtime"]["orders"]
    ref = batch_json("fig4_14_ring", RING)
    assert rel_diff(got["final"]["positions"], ref["final"]["positions"]) > 1e-3


def test_a_flood_from_agents_credentials_changes_nothing(tmp_path):
    """Two rogues through the whole 12-agent lockstep run, each started after the world's
    first tick: agent 0's credentials (a flown agent) storm the keys it may not use
    (gs/cmd, agent 1's cmd, the clock, the join key) at full rate for 6 s (at most 200,000
    puts); agent 12's flood every key it may use (its commands, heartbeats,
    acknowledgements, joins with fresh nonces) for 6 s. The router drops the storm and
    the world listens only to the agents it expects: the ring is the batch run's to 1e-9,
    and the world counted nothing from either. Checked against "ACL widened" (the storm's
    orders reach the world, the ring changes)."""
    got, (storm, flood) = _with_rogues(tmp_path, [(0, "storm", "6"), (12, "flood", "6")])
    assert storm["puts"] > 1_000 and flood["puts"] > 1_000
    assert got["runtime"]["orders"] == [] and got["runtime"]["bad_messages"] == 0
    assert got["n"] == 12
    ref = batch_json("fig4_14_ring", RING)
    assert rel_diff(got["final"]["positions"], ref["final"]["positions"]) <= 1e-9


def test_tls_and_mutual_tls_carry_the_run_and_refuse_a_client_without_them(tmp_path):
    """`swarm up --tls` (certificates made for the run: a CA, the router's, one client's):
    every link is tls/, the run equals the batch run; a client that does not trust the
    run's CA cannot connect. With --mtls, a client without a certificate cannot either.
    The CA's private key is not among the run's files (mutation: make_certs writing
    ca.key fails the test)."""
    over = ["agents.n=3", "t_end=2.0", "control.dt=0.04"]
    ref = batch_json("fig4_14_ring", over)
    for mtls in (False, True):
        endpoint, seen = free_endpoint(), {}
        tls_ep = endpoint.replace("tcp/", "tls/")

        def on_start(procs, seen=seen, tls_ep=tls_ep, mtls=mtls):
            tls = procs.run_dir / "tls"
            seen["files"] = sorted(f.name for f in tls.iterdir())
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
        # the CA's key never reached the disk: nothing here can issue another certificate
        assert seen["files"] == ["ca.pem", "client.key", "client.pem", "router.key",
                                 "router.pem"]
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


def test_credentials_across_hosts_are_one_folder_and_mistakes_are_one_line(tmp_path):
    """`swarm credentials make DIR --agents N` writes what every process takes with
    --credentials DIR (each reads only its own file); it will not overwrite a folder
    without --force. Without the file a process needs, or an agent without --id, or
    `swarm up --no-router` with credentials the external router cannot know: one line."""
    from swarm.credentials import existing_credentials
    from swarm_protocol.access import agents_in

    folder = tmp_path / "c"

    def swarm(*args):
        return subprocess.run([sys.executable, "-m", "swarm", *args], capture_output=True,
                              text=True, timeout=120, cwd=ROGUE.parents[1])

    assert swarm("credentials", "make", str(folder), "--agents", "3").returncode == 0
    _, ids = existing_credentials(folder)
    assert ids == range(3) and agents_in(folder) == 3
    assert (folder / "acl.json").stat().st_mode & 0o777 == 0o600
    again = swarm("credentials", "make", str(folder), "--agents", "3")
    assert again.returncode == 2 and "already holds credentials" in again.stderr
    for args, words in (
            (["agent", "--credentials", str(folder), "--join-timeout", "1"], "needs --id"),
            (["agent", "--credentials", str(tmp_path), "--id", "1"], "no file 'agent-1'"),
            (["router", "--credentials", str(tmp_path)], "no file 'users'"),
            (["up", "fig4_14_ring", "--headless", "--no-router", "--run-dir",
              str(tmp_path / "run")], "--no-router: the router has its own credentials")):
        r = swarm(*args)
        assert r.returncode in (1, 2) and words in r.stderr, r.stderr
        assert "Traceback" not in r.stderr
