#!/usr/bin/env bash
# Compares the streaming recording CSV reader with numpy.loadtxt on the same file, in one run.
#
#   scripts/bench/csv_read_compare.sh [BUILD_DIR]
#
# BUILD_DIR (default build-release) must hold a Release build of accelpos_csv_read_bench:
#   cmake -S . -B build-release -G Ninja -DCMAKE_BUILD_TYPE=Release -DACCELPOS_BUILD_SERVICE=OFF
#   cmake --build build-release --target accelpos_csv_read_bench
# The benchmark generates the ~3 M row, 7-column file (header first, no comments, so that
# loadtxt's skiprows=1 skips exactly the header); NumPy then reads that very file. Uses
# Debian's /usr/bin/python3 (numpy 1.24).
set -euo pipefail
build_dir="${1:-build-release}"
bench="${build_dir}/tests/bench/accelpos_csv_read_bench"
[[ -x "${bench}" ]] || { echo "no ${bench}: build it first (see the header of $0)" >&2; exit 2; }

work="$(mktemp -d)"
trap 'rm -rf "${work}"' EXIT
csv="${work}/recording.csv"

ACCELPOS_CSV_BENCH_FILE="${csv}" "${bench}" --benchmark_format=json \
  --benchmark_out="${work}/bench.json" --benchmark_out_format=json > /dev/null

/usr/bin/python3 - "${csv}" "${work}/bench.json" <<'PY'
import json, os, sys, time
import numpy

csv, bench_json = sys.argv[1], sys.argv[2]
with open(bench_json) as f:
    report = json.load(f)
ours = [b for b in report["benchmarks"] if b["name"].startswith("BM_StreamingReaderFromFile")][0]
ours_rows_s = ours["items_per_second"]

# CPU time (as Google Benchmark's items_per_second) so that a loaded, shared machine does not
# skew the ratio; wall-clock rates are printed alongside.
wall0, cpu0 = time.perf_counter(), time.process_time()
data = numpy.loadtxt(csv, delimiter=",", comments="#", skiprows=1)
numpy_wall_s, numpy_cpu_s = time.perf_counter() - wall0, time.process_time() - cpu0
rows = data.shape[0]
numpy_rows_s = rows / numpy_cpu_s
unit = {"ns": 1e-9, "us": 1e-6, "ms": 1e-3, "s": 1.0}[ours.get("time_unit", "ns")]
ours_wall_rows_s = ours["rows_per_file"] / (ours["real_time"] * unit)

print(f"file: {os.path.getsize(csv) / 1e6:.1f} MB, {rows} rows x {data.shape[1]} columns")
print(f"build type: {report['context'].get('build_type', '?')}, host CPUs: {report['context']['num_cpus']}, "
      f"load average: {os.getloadavg()[0]:.1f}")
print(f"accelpos RecordingCsvReader: {ours_rows_s / 1e6:8.3f} M rows/s CPU   "
      f"({ours_wall_rows_s / 1e6:.3f} M rows/s wall)")
print(f"numpy {numpy.__version__} loadtxt:        {numpy_rows_s / 1e6:8.3f} M rows/s CPU   "
      f"({rows / numpy_wall_s / 1e6:.3f} M rows/s wall)")
print(f"ratio accelpos / numpy (CPU): {ours_rows_s / numpy_rows_s:7.2f}")
PY
