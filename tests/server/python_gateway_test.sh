#!/usr/bin/env bash
# The Python gateway example (scripts/gateway.py) against the real accelpos-server: proves the
# proto is usable outside C++ (service issue, "Tests"). Stubs are generated here, never
# committed (service.md "Other clients").
#   python_gateway_test.sh ACCELPOS_CLI ACCELPOS_SERVER SOURCE_DIR
# Exit 0 pass, 1 fail, 77 skipped (ctest SKIP_RETURN_CODE) when Debian's python3-grpcio /
# python3-protobuf or protobuf-compiler-grpc is missing (scripts/setup --profile test).
set -euo pipefail
cli=$1 server=$2 src=$3
py=/usr/bin/python3
plugin=/usr/bin/grpc_python_plugin

# The rls engine is measured at about 0.05 % on the thesis scenario with the true calibration;
# 1 % leaves room for the shorter 30 s recording (0.15 % measured with seed 1) while a client
# that swaps or misassigns accelerometer columns is off by far more (tried: |A1A2| 2.8 m).
rel_tolerance=0.01
# The C++ CLI (`accelpos stream --speed max`) sends the same samples in the same 50-sample
# batches, so its final |A1A2| must agree to rounding; only nominal_rate_hz may differ in its
# last digits (the CLI takes the first step, gateway.py the median step as formats.md says).
rel_tolerance_vs_cli=1e-9

if [ ! -x "$py" ] || ! "$py" -c 'import grpc, google.protobuf' 2>/dev/null; then
  echo "SKIPPED: $py with grpc and google.protobuf (python3-grpcio, python3-protobuf) missing"
  exit 77
fi
if [ ! -x "$plugin" ] || ! command -v protoc >/dev/null; then
  echo "SKIPPED: protoc or $plugin (protobuf-compiler, protobuf-compiler-grpc) missing"
  exit 77
fi

tmp=$(mktemp -d)
server_pid=
cleanup() {
  if [ -n "$server_pid" ]; then kill "$server_pid" 2>/dev/null || true; wait "$server_pid" 2>/dev/null || true; fi
  rm -rf "$tmp"
}
trap cleanup EXIT
fail() {
  echo "FAIL: $*" >&2
  for f in "$tmp"/*.out "$tmp"/*.err; do [ -s "$f" ] && { echo "--- $f" >&2; tail -20 "$f" >&2; }; done
  exit 1
}

mkdir -p "$tmp/stubs"
(cd "$src" && protoc --python_out="$tmp/stubs" --grpc_out="$tmp/stubs" \
  --plugin=protoc-gen-grpc="$plugin" -I proto \
  proto/accelpos/v1/common.proto proto/accelpos/v1/positioning.proto) || fail "protoc"

# start_server ARGS...: the server in the background on 127.0.0.1:0; sets server_pid and addr
# (HOST:PORT from its `listening on` line).
start_server() {
  # Created here: the background job opens them only once it is scheduled, and the first
  # sed below (set -e) must not race it (it lost once on a loaded machine).
  : >"$tmp/server.out"
  : >"$tmp/server.err"
  "$server" --listen 127.0.0.1:0 "$@" >"$tmp/server.out" 2>"$tmp/server.err" &
  server_pid=$!
  addr=
  for _ in $(seq 300); do  # up to 60 s for the first line (sanitizer builds start slowly)
    addr=$(sed -n '1s/^listening on //p' "$tmp/server.out")
    [ -n "$addr" ] && break
    kill -0 "$server_pid" 2>/dev/null || fail "the server ($*) exited before listening"
    sleep 0.2
  done
  [ -n "$addr" ] || fail "no 'listening on' line from the server ($*)"
}

start_server --db "$tmp/x.sqlite"

"$cli" sim --scenario thesis --seed 1 --duration 30 --out "$tmp/sim" >"$tmp/sim.out" 2>&1 \
  || fail "accelpos sim"

gateway=("$py" "$src/scripts/gateway.py" --stubs "$tmp/stubs" --server "$addr"
  --recording "$tmp/sim/recording.csv")

# Happy path: open (creating the sensor set), stream every batch, close, results.
rc=0
"${gateway[@]}" --sensor-set py-gateway --create-sensor-set \
  --calibration "$tmp/sim/calibration.json" >"$tmp/gateway.out" 2>"$tmp/gateway.err" || rc=$?
[ "$rc" -eq 0 ] || fail "gateway exited $rc, expected 0"
grep -q '^session .* opened$' "$tmp/gateway.out" || fail "no 'session ... opened' line"
grep -q '|A1A2|' "$tmp/gateway.out" || fail "no estimate printed"
"$py" - "$tmp/gateway.out" "$tmp/sim/truth.json" "$rel_tolerance" <<'EOF' || fail "final result"
import json, sys
result = json.loads(open(sys.argv[1]).read().splitlines()[-1])
truth = json.load(open(sys.argv[2]))["distance_a1_a2_m"]
got, tol = result["distance_a1_a2_m"], float(sys.argv[3])
err = abs(got - truth) / truth
print(f"{result.get('method')}: |A1A2| {got:.5f} m, truth {truth:.5f} m, error {100 * err:.3f} %")
sys.exit(0 if err <= tol else 1)
EOF

# The same recording through the C++ CLI gives the same final result.
"$cli" stream "$tmp/sim/recording.csv" --server "$addr" --sensor-set cli-gateway \
  --create-sensor-set --calibration "$tmp/sim/calibration.json" --speed max --json \
  >"$tmp/cli.out" 2>"$tmp/cli.err" || fail "accelpos stream"
"$py" - "$tmp/gateway.out" "$tmp/cli.out" "$rel_tolerance_vs_cli" <<'EOF' || fail "python vs cli"
import json, sys
py, cli = (json.loads(open(f).read().splitlines()[-1]) for f in sys.argv[1:3])
a, b = py["distance_a1_a2_m"], cli["distance_a1_a2_m"]
print(f"|A1A2| python {a!r} m, C++ CLI {b!r} m")
sys.exit(0 if py["method"] == cli["method"] and abs(a - b) <= float(sys.argv[3]) * b else 1)
EOF

# An unknown sensor set without --create-sensor-set: NOT_FOUND, exit 4 (refused).
rc=0
"${gateway[@]}" --sensor-set py-unknown --calibration "$tmp/sim/calibration.json" \
  >"$tmp/unknown.out" 2>"$tmp/unknown.err" || rc=$?
[ "$rc" -eq 4 ] || fail "unknown sensor set: gateway exited $rc, expected 4"

# Tokens: once one exists the gateway needs one; gateway:SET lets it stream into SET only.
"$cli" admin token create --scope gateway:py-token --description "python gateway" \
  --server "$addr" --json >"$tmp/token.out" 2>"$tmp/token.err" || fail "admin token create"
secret=$("$py" -c 'import json,sys; print(json.loads(open(sys.argv[1]).read().splitlines()[-1])["secret"])' "$tmp/token.out")
[ -n "$secret" ] || fail "no secret in the token create output"
rc=0
"${gateway[@]}" --sensor-set py-token --create-sensor-set \
  --calibration "$tmp/sim/calibration.json" >"$tmp/notoken.out" 2>"$tmp/notoken.err" || rc=$?
[ "$rc" -eq 4 ] || fail "no token: gateway exited $rc, expected 4 (UNAUTHENTICATED)"
grep -q "requires a token" "$tmp/notoken.err" || fail "no token: the reason is not printed"
rc=0
ACCELPOS_TOKEN=$secret "${gateway[@]}" --sensor-set py-token --create-sensor-set \
  --calibration "$tmp/sim/calibration.json" >"$tmp/token-ok.out" 2>"$tmp/token-ok.err" || rc=$?
[ "$rc" -eq 0 ] || fail "gateway:py-token into py-token: exited $rc, expected 0"
rc=0
"${gateway[@]}" --token "$secret" --sensor-set py-gateway \
  --calibration "$tmp/sim/calibration.json" >"$tmp/token-other.out" 2>"$tmp/token-other.err" \
  || rc=$?
[ "$rc" -eq 4 ] || fail "gateway:py-token into py-gateway: exited $rc, expected 4 (PERMISSION_DENIED)"

# No server on the port any more: exit 3 (unreachable).
kill "$server_pid"
wait "$server_pid" 2>/dev/null || true
server_pid=
rc=0
"${gateway[@]}" --sensor-set py-gateway >"$tmp/down.out" 2>"$tmp/down.err" || rc=$?
[ "$rc" -eq 3 ] || fail "stopped server: gateway exited $rc, expected 3"

# TLS with a client certificate (mutual TLS), throw-away certificates as the C++ tests'.
bash "$src/tests/data/tls/make_test_certs.sh" "$tmp/tls" >"$tmp/certs.out" 2>&1 \
  || fail "make_test_certs.sh (openssl)"
start_server --db "$tmp/tls.sqlite" --tls-cert "$tmp/tls/server.pem" \
  --tls-key "$tmp/tls/server.key" --tls-client-ca "$tmp/tls/ca.pem"
tls_gateway=("$py" "$src/scripts/gateway.py" --stubs "$tmp/stubs" --server "localhost:${addr##*:}"
  --recording "$tmp/sim/recording.csv" --sensor-set py-tls --create-sensor-set
  --calibration "$tmp/sim/calibration.json" --ca "$tmp/tls/ca.pem")
rc=0
"${tls_gateway[@]}" --cert "$tmp/tls/client.pem" --key "$tmp/tls/client.key" \
  >"$tmp/tls.out" 2>"$tmp/tls.err" || rc=$?
[ "$rc" -eq 0 ] || fail "mutual TLS gateway exited $rc, expected 0"
rc=0
"${tls_gateway[@]}" >"$tmp/tls-nocert.out" 2>"$tmp/tls-nocert.err" || rc=$?
[ "$rc" -eq 3 ] || fail "TLS gateway without a client certificate exited $rc, expected 3 (handshake refused)"

echo "PASS"
