"""A Foxglove WebSocket client for tests/tests/live.rs, speaking the protocol by hand with
`websockets` (no Foxglove code): offers subprotocol `foxglove.sdk.v1`, reads the channels the
server advertises, subscribes, decodes the `cdr` messages by their `ros2msg` layouts, sets a
parameter (once accepted, once refused) and calls the `switch` service with a plug-in that does
not exist. Prints one JSON object with what it saw (NaN values as null).

usage: live_client.py ws://127.0.0.1:PORT PARAM GOOD_VALUE BAD_VALUE
       live_client.py ws://127.0.0.1:PORT --watch N   (only watch until N /backdrive/live
                                                       messages arrived; no requests)
"""

import asyncio
import json
import struct
import sys
import time

import websockets

SUBPROTOCOL = "foxglove.sdk.v1"
TOPICS = ["/backdrive/truth", "/backdrive/command", "/backdrive/live", "/backdrive/events"]
BEFORE, AFTER = 15, 15  # truth messages before the set, and after its event


class Cdr:
    """Little-endian plain CDR after the 4-byte header; alignment counts from the body."""

    def __init__(self, data):
        assert data[:4] == b"\x00\x01\x00\x00", data[:4]
        self.b, self.o = data[4:], 0

    def take(self, fmt, size):
        self.o += -self.o % size
        (v,) = struct.unpack_from("<" + fmt, self.b, self.o)
        self.o += size
        return v

    def string(self):
        n = self.take("I", 4)
        s = self.b[self.o : self.o + n - 1].decode()
        self.o += n
        return s


def truth(data):
    c = Cdr(data)
    cycle, t = c.take("Q", 8), c.take("d", 8)
    c.take("I", 4), c.take("I", 4)
    j = [c.take("d", 8) for _ in range(8)]  # joint 0
    names = ["theta_m", "theta_l", "omega_m", "omega_l", "torque_motor", "shaft_torque", "d_l",
             "omega_model"]
    return dict(cycle=cycle, time=t, **dict(zip(names, j)))


def command(data):
    c = Cdr(data)
    cycle = c.take("Q", 8)
    c.take("Q", 8), c.take("I", 4), c.take("I", 4)
    return dict(cycle=cycle, torque_ref=c.take("d", 8))


def live(data, schema):
    fields = [l.split()[1] for l in schema.splitlines() if l and not l.startswith("#")]
    c = Cdr(data)
    out = {fields[0]: c.take("Q", 8)}
    for f in fields[1:]:
        v = c.take("d", 8)
        out[f] = None if v != v else v  # NaN (a joint the bench lacks) is not JSON
    return out


def event(data):
    c = Cdr(data)
    return dict(cycle=c.take("Q", 8), kind_code=c.take("I", 4), kind=c.string(),
                plugin=c.string(), detail=json.loads(c.string()))


async def connect(url):
    deadline = time.monotonic() + 120
    while True:
        try:
            return await websockets.connect(url, subprotocols=[SUBPROTOCOL], max_size=None)
        except (OSError, websockets.exceptions.InvalidHandshake):
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.1)


class Client:
    def __init__(self, ws, param, good, bad, watch=None):
        self.ws, self.param, self.good, self.bad = ws, param, good, bad
        self.watch = watch  # only watch until this many live messages arrived
        self.seen = {"truth": [], "command": [], "live": [], "events": [], "status": [],
                     "answers": {}, "subprotocol": ws.subprotocol}
        self.chans, self.subs, self.services, self.sent = {}, {}, {}, set()
        self.set_event = None  # truth messages seen when the set's event arrived
        self.get_retry_at = 0.0  # when an unanswered getParameters may be sent again

    async def send(self, msg):
        await self.ws.send(json.dumps(msg))

    def binary(self, m):
        seen = self.seen
        if m[0] == 1:  # messageData: subscription id, log time, payload
            sid, _log = struct.unpack_from("<IQ", m, 1)
            ch = self.chans[self.subs[sid]]
            topic, data = ch["topic"], m[13:]
            if topic == "/backdrive/truth":
                seen["truth"].append(truth(data))
            elif topic == "/backdrive/command":
                seen["command"].append(command(data))
            elif topic == "/backdrive/live":
                seen["live"].append(live(data, ch["schema"]))
            elif topic == "/backdrive/events":
                e = event(data)
                seen["events"].append(e)
                if e["kind"] == "set" and self.set_event is None:
                    self.set_event = len(seen["truth"])
        elif m[0] == 3:  # serviceCallResponse: service, call, encoding, payload
            _sid, _call, n = struct.unpack_from("<III", m, 1)
            seen["answers"]["switch"] = {"encoding": m[13 : 13 + n].decode(),
                                         "body": m[13 + n :].decode()}

    async def text(self, msg):
        seen, op = self.seen, msg.get("op")
        if op == "advertise":
            for c in msg["channels"]:
                self.chans[c["id"]] = c
            new = [c for c in msg["channels"] if c["topic"] in TOPICS]
            for c in new:
                self.subs[len(self.subs) + 1] = c["id"]
            await self.send({"op": "subscribe", "subscriptions": [
                {"id": s, "channelId": c} for s, c in self.subs.items()
                if c in [n["id"] for n in new]]})
            seen["channels"] = {c["topic"]: {k: c[k] for k in ("encoding", "schemaName",
                                                                "schemaEncoding")}
                                for c in self.chans.values()}
        elif op == "advertiseServices":
            for s in msg["services"]:
                self.services[s["name"]] = s["id"]
        elif op == "parameterValues":
            if msg.get("id") == "get" and not msg["parameters"]:
                # Asked before the bench's scheduler answered (the live view starts first):
                # ask again, as Foxglove's Parameters panel does.
                self.sent.discard("get")
                self.get_retry_at = time.monotonic() + 0.25
                seen["get_retries"] = seen.get("get_retries", 0) + 1
                return
            seen["answers"][msg.get("id")] = {p["name"]: p.get("value") for p in msg["parameters"]}
        elif op == "serviceCallFailure":
            seen["answers"]["switch"] = {"failure": msg["message"]}
        elif op == "status":
            seen["status"].append(msg)
        elif op == "serverInfo":
            seen["capabilities"] = msg.get("capabilities", [])

    async def act(self):
        """The next request once its turn has come; true when everything was seen."""
        seen, sent, answers = self.seen, self.sent, self.seen["answers"]
        if self.watch is not None:
            return len(seen["live"]) >= self.watch
        n = len(seen["truth"])
        if ("get" not in sent and "parameters" in seen.get("capabilities", [])
                and time.monotonic() >= self.get_retry_at):
            sent.add("get")
            await self.send({"op": "getParameters", "parameterNames": [], "id": "get"})
        if "set" not in sent and n >= BEFORE and "get" in answers:
            sent.add("set")
            await self.send({"op": "setParameters", "id": "set", "parameters": [
                {"name": self.param, "value": self.good, "type": "float64"}]})
        if "bad" not in sent and self.set_event is not None and "set" in answers:
            sent.add("bad")
            await self.send({"op": "setParameters", "id": "bad", "parameters": [
                {"name": self.param, "value": self.bad, "type": "float64"}]})
        if "switch" not in sent and "bad" in answers and "/backdrive/switch" in self.services:
            sent.add("switch")
            body = json.dumps({"plugin": "no_such_plugin", "params": {}}).encode()
            head = struct.pack("<BIII", 2, self.services["/backdrive/switch"], 1, 4) + b"json"
            await self.ws.send(head + body)
        return (self.set_event is not None and n >= self.set_event + AFTER
                and "switch" in answers)

    async def run(self):
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            try:
                m = await asyncio.wait_for(self.ws.recv(), timeout=60)
            except websockets.exceptions.ConnectionClosed as e:
                self.seen["closed"] = str(e)  # the run ended first; the test says what lacked
                break
            if isinstance(m, bytes):
                self.binary(m)
            else:
                await self.text(json.loads(m))
            if await self.act():
                break
        await self.ws.close()
        self.seen["sent"] = sorted(self.sent)
        print(json.dumps(self.seen))


async def main(argv):
    url = argv[1]
    if argv[2] == "--watch":
        client = Client(await connect(url), None, None, None, watch=int(argv[3]))
    else:
        client = Client(await connect(url), argv[2], float(argv[3]), float(argv[4]))
    await client.run()


if __name__ == "__main__":
    asyncio.run(main(sys.argv))
