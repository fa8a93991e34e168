"""Opens a backdrive recording with the ROS 2 ecosystem's readers and checks it.

Usage: check_recording.py RECORDING.mcap EXPORT.csv

- `rosbags` (`AnyReader`) opens it and decodes every message of every channel; the ground
  truth, commands and `/joint_states` equal, value for value, the CSV `backdrive export` wrote.
- `mcap_ros2` decodes every message too, with the same values.
- The file's messages are in log-time order as stored, on a real (post-2020) timeline.
- A controller graph's `/backdrive/signals` (if recorded): its layout is in the channel
  metadata, and signals named `d_hat_l` / `omega_l_ref` equal the command's `d_hat` /
  `omega_l_ref` diagnostics of the same cycle (joint 0), in both readers.

Prints one JSON object (message counts per topic, events) and exits 0, or prints what
differed and exits 1.
"""

import csv
import json
import math
import sys
from pathlib import Path

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

DIAG_SLOTS = 4
DIAG_D_HAT = 0
DIAG_OMEGA_L_REF = 1
YEAR_2020_NS = 1_577_836_800_000_000_000


def same(a, b):
    return (math.isnan(a) and math.isnan(b)) or a == b


def check(cond, what):
    if not cond:
        print(f"MISMATCH: {what}", file=sys.stderr)
        sys.exit(1)


def rows_of(path):
    with open(path, newline="") as f:
        return [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]


def rosbags_messages(path):
    """Every message, decoded by rosbags with the types the file's schemas define."""
    out = {}
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        for conn, _t, raw in reader.messages():
            out.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    return out


def mcap_ros2_messages(path):
    out = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        check(reader.get_header().profile == "ros2", "profile ros2")
        for _schema, channel, _message, msg in reader.iter_decoded_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append(msg)
    return out


def check_order(path):
    """Log times as stored in the file (no sorting by the reader) never go back."""
    last = 0
    n = 0
    with open(path, "rb") as f:
        for _s, channel, message in make_reader(f).iter_messages(log_time_order=False):
            check(message.log_time >= last, f"message {n} on {channel.topic} at {message.log_time} after {last}")
            last = message.log_time
            n += 1
    check(last > YEAR_2020_NS, f"log times on a real timeline ({last})")
    return n


def check_trace(msgs, rows, get):
    """The truth, commands and joint states of `msgs` against the exported rows."""
    truth, cmd, js = msgs["/backdrive/truth"], msgs["/backdrive/command"], msgs["/joint_states"]
    check(len(truth) == len(rows) == len(js), f"{len(truth)} truths, {len(js)} joint states, {len(rows)} rows")
    commands = {get(c, "cycle"): c for c in cmd}
    for g, j, r in zip(truth, js, rows):
        t = get(g, "joints")[0]
        want = {
            "t": get(g, "time"),
            "theta_m": get(t, "theta_m"),
            "theta_l": get(t, "theta_l"),
            "omega_m": get(t, "omega_m"),
            "omega_l": get(t, "omega_l"),
            "dtheta": get(t, "theta_m") - get(t, "theta_l"),
            "torque_motor": get(t, "torque_motor"),
            "shaft_torque": get(t, "shaft_torque"),
            "d_l": get(t, "d_l"),
            "omega_model": get(t, "omega_model"),
        }
        c = commands.get(get(g, "cycle"))
        nan = float("nan")
        want["torque_ref"] = float(get(c, "torque_ref")[0]) if c is not None else nan
        want["d_hat"] = float(get(c, "diag")[DIAG_D_HAT]) if c is not None else nan
        want["omega_l_ref"] = float(get(c, "diag")[DIAG_OMEGA_L_REF]) if c is not None else nan
        for k, v in want.items():
            check(same(float(v), r[k]), f"cycle {get(g, 'cycle')} {k}: {v} != {r[k]}")
        check(list(get(j, "name")) == ["motor", "load"], "joint names")
        check([float(x) for x in get(j, "position")] == [want["theta_m"], want["theta_l"]], "positions")
        check([float(x) for x in get(j, "velocity")] == [want["omega_m"], want["omega_l"]], "velocities")
        check([float(x) for x in get(j, "effort")] == [want["torque_motor"], want["shaft_torque"]], "efforts")


def check_signals(msgs, get, declared):
    """The graph signals of `msgs` against the commands of their cycles; their count.

    `declared` are the signal names the channel's metadata lists: each of them that also goes
    into a command's diagnostics must be in every message and equal that value."""
    signals = msgs.get("/backdrive/signals", [])
    commands = {get(c, "cycle"): c for c in msgs["/backdrive/command"]}
    compared = 0
    for s in signals:
        c = commands.get(get(s, "cycle"))
        check(c is not None, f"signals of cycle {get(s, 'cycle')} without a command")
        for name, slot in (("d_hat_l", DIAG_D_HAT), ("omega_l_ref", DIAG_OMEGA_L_REF)):
            if name not in declared:
                continue
            check(hasattr(s, name), f"cycle {get(s, 'cycle')}: declared signal {name} not decoded")
            v, want = float(get(s, name)[0]), float(get(c, "diag")[slot])
            check(same(v, want), f"cycle {get(s, 'cycle')} signal {name}: {v} != {want}")
            compared += 1
    check(not signals or compared > 0, f"{len(signals)} signal messages, no value compared")
    return len(signals)


def signal_layout(path):
    """The names and units the signals channel's metadata gives (none without it)."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    for ch in summary.channels.values():
        if ch.topic == "/backdrive/signals":
            return json.loads(ch.metadata["signals"])
    return []


def events_of(msgs, get):
    return [
        {
            "cycle": get(e, "cycle"),
            "kind": get(e, "kind"),
            "kind_code": get(e, "kind_code"),
            "plugin": get(e, "plugin"),
            "detail": json.loads(get(e, "detail")),
        }
        for e in msgs.get("/backdrive/events", [])
    ]


def main():
    path, csv_path = Path(sys.argv[1]), Path(sys.argv[2])
    rows = rows_of(csv_path)
    written = check_order(path)
    rb = rosbags_messages(path)
    mr = mcap_ros2_messages(path)
    counts = {k: len(v) for k, v in rb.items()}
    check(counts == {k: len(v) for k, v in mr.items()}, "both readers decode every message")
    check(sum(counts.values()) == written, f"{sum(counts.values())} decoded of {written}")
    check_trace(rb, rows, getattr)
    check_trace(mr, rows, getattr)
    events = events_of(rb, getattr)
    check(events == events_of(mr, getattr), "events decode alike")
    layout = signal_layout(path)
    declared = {s["name"] for s in layout}
    signals = check_signals(rb, getattr, declared)
    check(signals == check_signals(mr, getattr, declared), "signals decode alike")
    out = {"counts": counts, "events": events, "rows": len(rows), "signals": layout}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
