"""The remote side of the Zenoh interop test (tests/tests/zenoh.rs), in the eclipse-zenoh Python
client of the same version as the daemon's crate (1.10.2).

It opens a Zenoh session in router mode (there is no zenohd on PyPI): TLS with the test's
certificates, Zenoh's user/password authentication against a dictionary file, and Zenoh's ACL
(operators may query commands, observers may only subscribe). Then, as Zenoh clients of that
router:

- an operator waits for the liveliness tokens of both daemons and of both vehicle links,
  subscribes to their vehicle state, waits for the command queryable's matching status, sends
  `arm` to the first vehicle and watches its telemetry until it reports armed;
- an observer subscribes (allowed) and sends `arm` to the second vehicle (refused by the ACL);
- a client with a wrong password tries to open a session (refused by the router).

Every wait is on a Zenoh event (liveliness, matching status, a sample, a reply) with a deadline,
never a sleep. Progress and results are JSON lines on stdout; the Rust test reads them. The
router keeps running until stdin closes, so the Rust side can check its own view before the
daemons lose their router.

The router listens on a TCP port the OS handed out a moment before (bound, read, released):
the Python API cannot report the port of a `tls/127.0.0.1:0` listener.
"""

import argparse
import json
import socket
import sys
import threading
import time

import zenoh

DEADLINE_S = 20.0


def emit(**kw):
    print(json.dumps(kw), flush=True)


def free_port():
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def acl(vehicles_root="parcelgcs/**"):
    """Zenoh's access control: deny by default; daemons may do anything under parcelgcs/**;
    operators may subscribe, query and use liveliness; observers may subscribe and use
    liveliness only. Egress (what the router sends to a face) is open for everyone's reads."""
    everything = [
        "put", "delete", "declare_subscriber", "query", "declare_queryable", "reply",
        "liveliness_token", "declare_liveliness_subscriber", "liveliness_query",
    ]
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": [
            {"id": "daemon_all", "messages": everything, "flows": ["ingress", "egress"],
             "permission": "allow", "key_exprs": [vehicles_root]},
            {"id": "read_egress", "messages": everything, "flows": ["egress"],
             "permission": "allow", "key_exprs": [vehicles_root]},
            {"id": "subscribe", "flows": ["ingress"], "permission": "allow",
             "messages": ["declare_subscriber", "declare_liveliness_subscriber",
                          "liveliness_query"],
             "key_exprs": [vehicles_root]},
            {"id": "command", "flows": ["ingress"], "permission": "allow",
             "messages": ["query"],
             "key_exprs": ["parcelgcs/*/cmd/*", "parcelgcs/*/config/*"]},
        ],
        "subjects": [
            {"id": "daemons", "usernames": ["daemon"]},
            {"id": "operators", "usernames": ["operator"]},
            {"id": "observers", "usernames": ["observer"]},
        ],
        "policies": [
            {"rules": ["daemon_all"], "subjects": ["daemons"]},
            {"rules": ["read_egress", "subscribe", "command"], "subjects": ["operators"]},
            {"rules": ["read_egress", "subscribe"], "subjects": ["observers"]},
        ],
    }


def router_config(args, port):
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps("router"))
    c.insert_json5("listen/endpoints", json.dumps([f"tls/127.0.0.1:{port}"]))
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("transport/link/tls/listen_certificate", json.dumps(args.cert))
    c.insert_json5("transport/link/tls/listen_private_key", json.dumps(args.key))
    c.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(args.dictionary))
    c.insert_json5("access_control", json.dumps(acl()))
    return c


def client_config(args, endpoint, user, password):
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps("client"))
    c.insert_json5("connect/endpoints", json.dumps([endpoint]))
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(args.ca))
    c.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
    c.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
    # Fail the open instead of retrying for ever when the router refuses us.
    c.insert_json5("connect/timeout_ms", "3000")
    c.insert_json5("connect/exit_on_failure", "true")
    return c


class Latest:
    """The newest vehicle state of each vehicle, and an event per change."""

    def __init__(self):
        self.cond = threading.Condition()
        self.state = {}
        self.encodings = {}

    def on_sample(self, sample):
        parts = str(sample.key_expr).split("/")
        if len(parts) < 4:
            return
        vehicle = parts[1]
        with self.cond:
            self.state[vehicle] = json.loads(sample.payload.to_bytes())
            self.encodings[vehicle] = str(sample.encoding)
            self.cond.notify_all()

    def wait(self, pred, what):
        end = time.monotonic() + DEADLINE_S
        with self.cond:
            while not pred(self.state):
                left = end - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"timed out waiting for {what}: {self.state}")
                self.cond.wait(left)


def wait_tokens(session, keys):
    """Waits until every liveliness key in `keys` is alive (history: already-declared count)."""
    seen = set()
    cond = threading.Condition()

    def on_token(sample):
        if sample.kind == zenoh.SampleKind.PUT:
            with cond:
                seen.add(str(sample.key_expr))
                cond.notify_all()

    sub = session.liveliness().declare_subscriber("parcelgcs/*/alive/*", on_token, history=True)
    end = time.monotonic() + DEADLINE_S
    with cond:
        while not set(keys) <= seen:
            left = end - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"liveliness tokens {sorted(set(keys) - seen)} not seen")
            cond.wait(left)
    sub.undeclare()
    return sorted(seen)


def wait_matching(querier):
    cond = threading.Condition()
    state = {"matching": querier.matching_status}

    def on_status(status):
        with cond:
            state["matching"] = status.matching
            cond.notify_all()

    listener = querier.declare_matching_listener(on_status)
    end = time.monotonic() + DEADLINE_S
    with cond:
        while not (state["matching"] or querier.matching_status):
            left = end - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no queryable matches {querier.key_expr}")
            cond.wait(left)
    listener.undeclare()


def query(querier):
    """(ok replies as JSON, error replies as text) of one query."""
    oks, errs = [], []
    for reply in querier.get():
        if reply.ok is not None:
            oks.append({
                "json": json.loads(reply.ok.payload.to_bytes()),
                "encoding": str(reply.ok.encoding),
            })
        else:
            errs.append(reply.err.payload.to_string())
    return oks, errs


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--ca", required=True)
    p.add_argument("--cert", required=True)
    p.add_argument("--key", required=True)
    p.add_argument("--dictionary", required=True)
    p.add_argument("--operator-password", required=True)
    p.add_argument("--observer-password", required=True)
    p.add_argument("--vehicles", required=True, help="comma-separated: first is commanded")
    args = p.parse_args()
    vehicles = args.vehicles.split(",")
    commanded, other = vehicles[0], vehicles[1]

    # No zenoh.init_log_*: its log goes to stdout, which carries this script's JSON lines.
    port = free_port()
    router = zenoh.open(router_config(args, port))
    endpoint = f"tls/127.0.0.1:{port}"
    emit(event="router_up", endpoint=endpoint, zid=str(router.info.zid()))

    operator = zenoh.open(client_config(args, endpoint, "operator", args.operator_password))
    tokens = wait_tokens(
        operator,
        [f"parcelgcs/{v}/alive/{w}" for v in vehicles for w in ("daemon", "link")],
    )
    emit(event="tokens", tokens=tokens)

    latest = Latest()
    sub = operator.declare_subscriber("parcelgcs/*/vehicle/state", latest.on_sample)
    latest.wait(lambda s: all(v in s for v in vehicles), "the state of both vehicles")
    emit(event="telemetry", state=latest.state, encodings=latest.encodings)

    querier = operator.declare_querier(f"parcelgcs/{commanded}/cmd/arm", timeout=15.0)
    wait_matching(querier)
    oks, errs = query(querier)
    emit(event="operator_arm", oks=oks, errors=errs)
    latest.wait(lambda s: s.get(commanded, {}).get("armed") is True, f"{commanded} armed")
    emit(event="armed_seen", state=latest.state)

    observer = zenoh.open(client_config(args, endpoint, "observer", args.observer_password))
    seen_by_observer = Latest()
    obs_sub = observer.declare_subscriber(f"parcelgcs/{other}/vehicle/state",
                                          seen_by_observer.on_sample)
    seen_by_observer.wait(lambda s: other in s, "the observer's first sample")
    obs_querier = observer.declare_querier(f"parcelgcs/{other}/cmd/arm", timeout=3.0)
    o_oks, o_errs = query(obs_querier)
    # A heartbeat after the refused query: the other vehicle is still disarmed.
    seen_by_observer.state.clear()
    seen_by_observer.wait(lambda s: other in s, "a sample after the observer's query")
    emit(event="observer_arm", oks=o_oks, errors=o_errs,
         subscribed=True, state_after=seen_by_observer.state.get(other))

    try:
        bad = zenoh.open(client_config(args, endpoint, "operator", "wrong-password"))
        emit(event="wrong_password", refused=False)
        bad.close()
    except zenoh.ZError as e:
        emit(event="wrong_password", refused=True, error=str(e))

    obs_sub.undeclare()
    observer.close()
    sub.undeclare()
    operator.close()
    emit(event="done")
    # The router stays up until the Rust side is done with it.
    sys.stdin.read()
    router.close()


if __name__ == "__main__":
    try:
        main()
    except Exception as e:  # reported to the Rust side as a line, then a failing exit
        emit(event="error", error=f"{type(e).__name__}: {e}")
        sys.exit(1)
