"""`pkm rt --live` / `--record` / `--tune` from Python, as a user's scripts would use them:
a Foxglove-protocol client (PyPI `websockets`) subscribed to a lockstep run receives the
values of the run's recording at the same cycles; the recording (read with PyPI `mcap`) holds
every sample of `pkm simulate`'s CSV series to the last digit; a gain change through the
protocol is applied at the cycle the report names, a refused one is answered with its reason,
and the run equals `pkm simulate` of the saved gains. All runs are lockstep: nothing depends
on timing."""

import csv
import json
import re
import struct
import subprocess
import threading

import pytest

websockets_sync = pytest.importorskip("websockets.sync.client")
mcap_reader = pytest.importorskip("mcap.reader")

from conftest import _pkm_binary  # noqa: E402

LABEL = "Adaptive TSM"
DURATION = "0.2"
PERIOD_NS = 100_000  # 10 kHz


class LiveRun:
    """`pkm rt ... --live 127.0.0.1:0 --live-wait 60` started; `.url` once it serves."""

    def __init__(self, *args):
        self.proc = subprocess.Popen(
            [str(_pkm_binary()), "rt", *args, "--live", "127.0.0.1:0", "--live-wait", "60"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.err = []
        self.url = None
        for line in self.proc.stderr:
            self.err.append(line)
            m = re.search(r"live: (ws://\S+/)", line)
            if m:
                self.url = m.group(1)
                break
        assert self.url, "".join(self.err)
        self._drain = threading.Thread(target=lambda: self.err.extend(self.proc.stderr), daemon=True)
        self._drain.start()

    def wait(self):
        out = self.proc.stdout.read()
        code = self.proc.wait(timeout=600)
        self._drain.join(timeout=60)
        return code, out, "".join(self.err)


def connect(url):
    return websockets_sync.connect(url, subprotocols=["foxglove.websocket.v1"], max_size=None, open_timeout=60)


def next_op(ws, op):
    while True:
        m = ws.recv(timeout=60)
        if isinstance(m, str):
            v = json.loads(m)
            if v["op"] == op:
                return v


def subscribe_all(ws, adv=None):
    """serverInfo and advertise (unless `adv` was read already), then a subscription per
    channel (id = 10 + channel id); topic by subscription id."""
    if adv is None:
        info = next_op(ws, "serverInfo")
        assert "parameters" in info["capabilities"]
        adv = next_op(ws, "advertise")
    topics = {10 + ch["id"]: ch["topic"] for ch in adv["channels"]}
    assert set(topics.values()) == {"/pkm/joints", "/pkm/pose", "/pkm/controller", "/pkm/timing"}
    ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": s, "channelId": s - 10} for s in topics]}))
    return topics


def receive_until_closed(ws, topics):
    """Every message data frame until the server closes: (topic, log time ns, payload)."""
    data = []
    try:
        while True:
            m = ws.recv(timeout=60)
            if isinstance(m, bytes):
                assert m[0] == 0x01
                sid, log_time = struct.unpack_from("<IQ", m, 1)
                data.append((topics[sid], log_time, json.loads(m[13:])))
    except Exception as e:  # the server closed the connection at the end of the run
        assert "close" in type(e).__name__.lower() or "closed" in str(e).lower(), repr(e)
    return data


def recording(path, topic):
    """{log time ns: payload} of `topic` in the MCAP file at `path` (Python's `mcap`)."""
    out = {}
    with open(path, "rb") as f:
        for _schema, channel, message in mcap_reader.make_reader(f).iter_messages(topics=[topic]):
            assert channel.message_encoding == "json"
            out[message.log_time] = json.loads(message.data)
    return out


def csv_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def simulate_csv(pkm_cli, scenario, out):
    code, _, err = pkm_cli(
        "simulate", str(scenario), "--controller", LABEL, "--duration", DURATION, "--quiet",
        "--replay", "none", "--out", str(out),
    )
    assert code == 0, err
    return csv_rows(out / "series-adaptive-tsm.csv")


def assert_recording_holds_the_csv(rows, joints, controller):
    """Every CSV sample, to the last digit: desired and measured joints, errors, torques,
    estimates and the sliding variable, at the sample's cycle."""
    assert len(rows) > 100
    for row in rows:
        cycle = round(float(row["t"]) * 10_000)
        j = joints[cycle * PERIOD_NS]
        c = controller[cycle * PERIOD_NS]
        assert j["cycle"] == cycle
        for i in range(4):
            assert j["q_d"][i] == float(row[f"qd{i + 1}"]), (cycle, "q_d", i)
            assert j["q"][i] == float(row[f"q{i + 1}"]), (cycle, "q", i)
            assert j["e_q"][i] == float(row[f"eq{i + 1}"]), (cycle, "e_q", i)
            assert j["tau"][i] == float(row[f"tau{i + 1}"]), (cycle, "tau", i)
            assert c["s"][i] == float(row[f"s{i + 1}"]), (cycle, "s", i)
        names = ["theta_m_p", "theta_I_p", "theta_I_a", "theta_m_a_r_Ga"]
        assert c["theta"] == [float(row[n]) for n in names], (cycle, "theta")


def test_a_live_client_receives_the_recorded_values_and_the_recording_holds_the_csv(tmp_path, pkm_cli):
    mcap_path = tmp_path / "run.mcap"
    run = LiveRun(
        "--scenario", "paper-s1", "--controller", LABEL, "--lockstep", "--duration", DURATION,
        "--live-rate", "1000", "--record", str(mcap_path), "--out", str(tmp_path / "run.json"), "--quiet",
    )
    with connect(run.url) as ws:
        topics = subscribe_all(ws)
        data = receive_until_closed(ws, topics)
    code, _, err = run.wait()
    assert code == 0, err

    joints = recording(mcap_path, "/pkm/joints")
    controller = recording(mcap_path, "/pkm/controller")
    assert len(joints) == 2000, "every cycle is recorded"
    # what the client received equals the recording at the same cycles
    got = [(t, v) for topic, t, v in data if topic == "/pkm/joints"]
    assert len(got) > 10, f"{len(got)} messages received"
    for t, v in got:
        assert v == joints[t], t
        assert v["cycle"] * PERIOD_NS == t
    # every tenth cycle (1000 Hz of a 10 kHz run), as asked
    assert all(v["cycle"] % 10 == 0 for _, v in got)

    # the recording holds every sample of the simulator's CSV of the same run
    rows = simulate_csv(pkm_cli, "paper-s1", tmp_path / "sim")
    assert_recording_holds_the_csv(rows, joints, controller)


def test_a_gain_change_through_the_protocol_is_applied_and_a_refused_one_changes_nothing(tmp_path, pkm_cli):
    code, text, err = pkm_cli("scenario", "show", "paper-s1")
    assert code == 0, err
    # no ramp: the change is applied whole at the cycle the report names
    scenario = tmp_path / "tunable.toml"
    scenario.write_text(text + "\n[tuning]\nramp_s = 0.0\n[tuning.gains]\nk1 = { min = 500.0, max = 2000.0 }\n")
    saved = tmp_path / "tuned.toml"
    mcap_path = tmp_path / "tuned.mcap"
    report = tmp_path / "tuned.json"
    run = LiveRun(
        "--scenario", str(scenario), "--controller", LABEL, "--lockstep", "--duration", DURATION,
        "--tune", "--tune-save", str(saved), "--record", str(mcap_path), "--out", str(report), "--quiet",
    )
    statuses = []
    with connect(run.url) as ws:
        info = next_op(ws, "serverInfo")
        assert "parameters" in info["capabilities"]
        adv = next_op(ws, "advertise")
        # before subscribing: the run waits for a subscriber, so these arrive before cycle 0
        for value in (5000.0, 1200.0):
            ws.send(json.dumps({"op": "setParameters", "id": str(value),
                                "parameters": [{"name": "/gains/k1", "value": value}]}))
            statuses.append(next_op(ws, "status"))
            answer = next_op(ws, "parameterValues")
            assert answer["id"] == str(value)
            statuses[-1]["value"] = [p["value"] for p in answer["parameters"] if p["name"] == "/gains/k1"][0]
        topics = subscribe_all(ws, adv)
        receive_until_closed(ws, topics)
    code, _, err = run.wait()
    assert code == 0, err

    # the client was told: refused with its reason (value unchanged), then accepted
    assert statuses[0]["level"] == 2 and "500 to 2000" in statuses[0]["message"], statuses[0]
    assert statuses[0]["value"] == 1000.0
    assert statuses[1]["level"] == 0, statuses[1]
    assert statuses[1]["value"] == 1200.0

    # the report names the change (and the refusal)
    tuning = json.loads(report.read_text())["settings"]["tuning"]
    [change] = tuning["changes"]
    assert (change["cycle"], change["gain"], change["old"], change["new"]) == (0, "k1", 1000.0, 1200.0)
    assert change["client"].startswith("127.0.0.1:")
    assert [r["value"] for r in tuning["refused"]] == [5000.0]

    # the run equals `pkm simulate` of the gains saved at its end, and differs from the untuned
    joints = recording(mcap_path, "/pkm/joints")
    controller = recording(mcap_path, "/pkm/controller")
    rows = simulate_csv(pkm_cli, saved, tmp_path / "sim-tuned")
    assert_recording_holds_the_csv(rows, joints, controller)
    untuned = simulate_csv(pkm_cli, "paper-s1", tmp_path / "sim-untuned")
    assert untuned[0]["tau1"] != rows[0]["tau1"]


def test_tuning_options_and_bounds_are_checked_with_their_location(tmp_path, pkm_cli):
    args = ["rt", "--scenario", "paper-s1", "--controller", LABEL, "--lockstep", "--duration", "0.01",
            "--out", str(tmp_path / "r.json"), "--quiet"]
    code, _, err = pkm_cli(*args, "--tune")
    assert code == 2 and "--tune: needs --live" in err, err
    code, text, err = pkm_cli("scenario", "show", "paper-s1")
    assert code == 0, err
    bad = tmp_path / "bad.toml"
    bad.write_text(text + "\n[tuning.gains]\ngamma = { max = 1.5 }\n")
    args[2] = str(bad)
    code, _, err = pkm_cli(*args, "--live", "127.0.0.1:0", "--tune")
    line = len(text.splitlines()) + 3
    assert code == 2, err
    assert f"bad.toml:{line}: invalid value for `tuning.gains.gamma`" in err, err
    assert "a tunable gain of `adaptive-tsm`: k1, k2, k3, k4" in err, err
    bad.write_text(text + "\n[tuning]\nramp_s = 20.0\n")
    code, _, err = pkm_cli(*args)
    assert code == 2 and "`tuning.ramp_s`: 20 (allowed: 0 to 10 s)" in err, err


def test_a_recorded_simulation_holds_every_step_and_its_csv(tmp_path, pkm_cli):
    """`pkm simulate --record`: every control step on every channel, and at the rows of the
    run's CSV series the same values to the last digit, poses included."""
    mcap_path = tmp_path / "sim.mcap"
    code, _, err = pkm_cli(
        "simulate", "paper-s1", "--controller", LABEL, "--duration", DURATION, "--quiet",
        "--replay", "none", "--out", str(tmp_path / "sim"), "--record", str(mcap_path),
    )
    assert code == 0, err
    joints = recording(mcap_path, "/pkm/joints")
    controller = recording(mcap_path, "/pkm/controller")
    pose = recording(mcap_path, "/pkm/pose")
    truth = recording(mcap_path, "/pkm/truth")
    steps = round(float(DURATION) * 10_000)
    for ch in (joints, controller, pose, truth):
        assert sorted(ch) == [k * PERIOD_NS for k in range(steps)], "every control step"
    rows = csv_rows(tmp_path / "sim" / "series-adaptive-tsm.csv")
    assert_recording_holds_the_csv(rows, joints, controller)
    for row in rows:
        p = pose[round(float(row["t"]) * 10_000) * PERIOD_NS]
        for i, c in enumerate(["x", "y", "z", "alpha"]):
            assert p["x"][i] == float(row[f"X_{c}"]), (row["t"], "x", i)
            assert p["x_d"][i] == float(row[f"Xd_{c}"]), (row["t"], "x_d", i)
            assert p["e_c"][i] == float(row[f"eX_{c}"]), (row["t"], "e_c", i)
