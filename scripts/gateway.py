#!/usr/bin/python3
"""A minimal sensor gateway in Python: streams a recording CSV into an accelpos server.

An example for writing your own gateway against proto/accelpos/v1/positioning.proto
(PositioningService.Stream). It mirrors `accelpos stream --speed max`: open a session, send
the samples as numbered columnar batches as fast as the server takes them, print estimates
as they arrive, close, and print each engine's final result as a formats.md JSON line (the
last line is the first engine's result).

Needs Debian's python3-grpcio and python3-protobuf (run with /usr/bin/python3) and stubs
generated from the protos (never committed), e.g.:
  protoc --python_out=STUBS --grpc_out=STUBS \
      --plugin=protoc-gen-grpc=/usr/bin/grpc_python_plugin -I proto \
      proto/accelpos/v1/common.proto proto/accelpos/v1/positioning.proto
  scripts/gateway.py --stubs STUBS --server 127.0.0.1:50061 --sensor-set demo \
      --recording out/thesis/recording.csv --calibration out/thesis/calibration.json

Security as the CLI's: --token SECRET (or ACCELPOS_TOKEN) is sent as `authorization: Bearer
SECRET` metadata (a gateway token has scope gateway:SENSOR_SET); --ca FILE (or ACCELPOS_CA)
turns on TLS with that CA, --cert/--key add a client certificate (mutual TLS).

Exit codes (as the CLI's): 0 ok, 1 failed, 2 usage, 3 server unreachable, 4 refused.
"""
import argparse
import csv
import math
import os
import re
import statistics
import sys

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_UNREACHABLE, EXIT_REFUSED = 0, 1, 2, 3, 4
COLUMNS = ("t", "gyro", "a1x", "a1y", "a2x", "a2y")  # what positioning needs (formats.md)
METADATA = re.compile(r"^#\s*([a-z_]+):\s*(.*?)\s*$")  # `# key: value`


class RecordingError(Exception):
    pass


def read_recording(path):
    """formats.md recording CSV -> (metadata dict, {column: [float, ...]})."""
    metadata, lines = {}, []
    with open(path, newline="") as f:
        for number, line in enumerate(f, start=1):
            if line.startswith("#"):
                m = METADATA.match(line)
                if m and not lines:
                    metadata[m.group(1)] = m.group(2)
            elif line.strip():
                lines.append((number, line))
    if not lines:
        raise RecordingError(f"{path}: no header line")
    rows = csv.reader(line for _, line in lines)
    header = [name.strip() for name in next(rows)]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise RecordingError(f"{path}: missing column(s) {', '.join(missing)}")
    index = {c: header.index(c) for c in COLUMNS}
    columns = {c: [] for c in COLUMNS}
    for (number, _), row in zip(lines[1:], rows):
        for c, i in index.items():
            try:
                value = float(row[i])
            except (IndexError, ValueError):
                raise RecordingError(f"{path}:{number}: column {c}: not a number") from None
            if not math.isfinite(value):
                raise RecordingError(f"{path}:{number}: column {c}: not finite")
            columns[c].append(value)
    return metadata, columns


def requests(pb, open_message, columns, batch):
    """The request iterator: grpc sends each message once the previous one is written, so
    HTTP/2 flow control paces this generator to what the server takes."""
    yield pb.GatewayMessage(open=open_message)
    n = len(columns["t"])
    for seq, start in enumerate(range(0, n, batch), start=1):
        part = {c: v[start:start + batch] for c, v in columns.items()}
        yield pb.GatewayMessage(batch=pb.SampleBatch(
            seq=seq, t_s=part["t"], gyro=part["gyro"], a1x=part["a1x"], a1y=part["a1y"],
            a2x=part["a2x"], a2y=part["a2y"]))
    yield pb.GatewayMessage(close=pb.SessionCloseRequest())


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--server", default="127.0.0.1:50061", help="HOST:PORT")
    p.add_argument("--sensor-set", required=True, help="sensor set id")
    p.add_argument("--recording", required=True, help="recording CSV (formats.md)")
    p.add_argument("--calibration", help="calibration JSON to use instead of the stored one")
    p.add_argument("--batch", type=int, default=50, help="samples per batch")
    p.add_argument("--engine", action="append", default=[], help="rls, ekf-aug, ekf, analytic")
    p.add_argument("--create-sensor-set", action="store_true", help="create it when unknown")
    p.add_argument("--stubs", help="directory holding the generated accelpos/v1/*_pb2*.py")
    p.add_argument("--token", default=os.environ.get("ACCELPOS_TOKEN", ""),
                   help="bearer token (env ACCELPOS_TOKEN)")
    p.add_argument("--ca", default=os.environ.get("ACCELPOS_CA", ""),
                   help="PEM CA of the server's certificate: use TLS (env ACCELPOS_CA)")
    p.add_argument("--cert", help="PEM client certificate for mutual TLS (with --key)")
    p.add_argument("--key", help="PEM private key of --cert")
    args = p.parse_args()
    if bool(args.cert) != bool(args.key):
        p.error("--cert and --key go together")
    if args.cert and not args.ca:
        p.error("--cert needs --ca (a client certificate is only sent over TLS)")
    if not 1 <= args.batch <= 10000:
        p.error("--batch must be in [1, 10000]")
    if args.stubs:
        sys.path.insert(0, args.stubs)
    try:
        import grpc
        from accelpos.v1 import common_pb2, positioning_pb2 as pb, positioning_pb2_grpc
    except ImportError as e:
        print(f"gateway: {e} (install python3-grpcio; generate the stubs, see --help)",
              file=sys.stderr)
        return EXIT_FAILED

    try:
        metadata, columns = read_recording(args.recording)
        calibration = open(args.calibration).read() if args.calibration else ""
        tls = None
        if args.ca:
            read = lambda path: open(path, "rb").read() if path else None
            tls = (read(args.ca), read(args.key), read(args.cert))
    except (OSError, RecordingError) as e:
        print(f"gateway: {e}", file=sys.stderr)
        return EXIT_FAILED
    units = {"volts": common_pb2.UNITS_VOLTS, "counts": common_pb2.UNITS_COUNTS,
             "si": common_pb2.UNITS_SI}.get(metadata.get("units", "volts"))
    t = columns["t"]
    steps = [b - a for a, b in zip(t, t[1:])]
    if units is None or not steps or min(steps) <= 0:
        print(f"gateway: {args.recording}: needs units volts|counts|si and >= 2 samples with "
              "increasing t", file=sys.stderr)
        return EXIT_FAILED
    open_message = pb.SessionOpen(
        sensor_set=args.sensor_set, units=units,
        nominal_rate_hz=1.0 / statistics.median(steps),  # formats.md: rate = median step
        engines=args.engine, calibration_json=calibration,
        create_sensor_set=args.create_sensor_set)

    # Keepalive as the CLI's (the server's enforcement policy permits these pings).
    options = [("grpc.keepalive_time_ms", 20000), ("grpc.keepalive_timeout_ms", 10000),
               ("grpc.http2.max_pings_without_data", 0)]
    if tls:
        credentials = grpc.ssl_channel_credentials(
            root_certificates=tls[0], private_key=tls[1], certificate_chain=tls[2])
        channel = grpc.secure_channel(args.server, credentials, options=options)
    else:
        channel = grpc.insecure_channel(args.server, options=options)
    # The token as plain metadata on both kinds of channel: the server reads it from the
    # request metadata in one place (service.md "Auth"), and gRPC Python sends call
    # credentials only over TLS.
    call_metadata = [("x-accelpos-sensor-set", args.sensor_set)]
    if args.token:
        call_metadata.append(("authorization", "Bearer " + args.token))
    stub = positioning_pb2_grpc.PositioningServiceStub(channel)
    closed, rejected = None, 0
    try:
        for m in stub.Stream(requests(pb, open_message, columns, args.batch),
                             metadata=call_metadata):
            kind = m.WhichOneof("kind")
            if kind == "opened":
                print(f"session {m.opened.session_id} opened")
            elif kind == "estimate":
                e = m.estimate
                print(f"t={e.t_s:7.2f} s {e.engine:8} {e.state:24} "
                      f"|A1A2| {e.distance_a1_a2_m:.4f}±{e.sigma_distance_a1_a2_m:.4f} m")
            elif kind == "convergence":
                c = m.convergence
                print(f"t={c.t_s:7.2f} s {c.engine:8} {c.from_state} -> {c.to_state}")
            elif kind == "rejected":
                rejected += 1
                r = m.rejected
                print(f"gateway: batch {r.seq} rejected ({r.code}): {r.message}", file=sys.stderr)
            elif kind == "closed":
                closed = m.closed
    except grpc.RpcError as e:
        print(f"gateway: {args.server}: {e.details()}", file=sys.stderr)
        unreachable = (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.DEADLINE_EXCEEDED)
        return EXIT_UNREACHABLE if e.code() in unreachable else EXIT_REFUSED
    finally:
        channel.close()
    if closed is None:
        print("gateway: the server did not send the final result", file=sys.stderr)
        return EXIT_FAILED
    print(f"session {closed.session_id} closed after {closed.applied_seq} batches, "
          f"{rejected} rejected")
    results = []
    for r in closed.results:
        if r.error:
            print(f"gateway: {r.engine}: {r.error}", file=sys.stderr)
        else:
            results.append(r.result_json)
    for line in results[1:] + results[:1]:  # the first engine's result last
        print(line)
    return EXIT_OK if results and rejected == 0 else EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
