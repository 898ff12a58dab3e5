// The service's load benchmark (issue #7 "Speed"): the real server in this process on a
// loopback port (its SQLite file in the temp folder), and N gateway streams on the same machine
// in a child process (this program run with --gateway-child), so that the server's CPU time is
// this process's.
//
// 1. In-process pipeline throughput: `workers` threads (one per core, as the server's pool)
//    each pushing the recording through fresh SessionPipelines, batches of 50; samples/s. Once
//    one session at a time per thread, once 16 interleaved (a batch each in turn, as each
//    worker holds 16 streams in (3)).
// 2. Paced load: N sessions at 1 kHz in batches of 50 (one batch per 50 ms each, the streams'
//    phases spread over the 50 ms, their start in the recording spread over 10 offsets, or all
//    the same in the `_synchronized` variant) for D seconds. Reports rejected batches (target 0)
//    and the sample-to-estimate latency per service.md "Measures" (the server's own histogram:
//    receipt of the batch holding the estimate's sample to the estimate's write, minus half the SG
//    window; p50/p99 interpolated in the histogram's buckets, max exact; target p99 < 50 ms),
//    and the same measured by the gateways (send of that batch to the estimate's arrival,
//    minus the half window; raw values, exact quantiles).
// 3. Saturation: S streams (16 per worker), all opened first, then sending unpaced (as fast as
//    flow control lets them) the same recording as (1) (30 s quick, 60 s full); the server's
//    samples/s until the first stream finishes, and its ratio to (1): the service-cost ratio
//    (target >= 0.6), per wall second (the gateways' process shares the cores) and per CPU
//    second of the server alone (what the service layer costs), the latter also against the
//    interleaved run (service_cost_ratio_cpu_interleaved).
//
// Sizes: the figures by default (200 sessions × 60 s); ACCELPOS_BENCH_QUICK=1 (what
// `scripts/run-benchmarks --quick` sets) runs 20 sessions × 5 s. ACCELPOS_LOAD_SESSIONS and
// ACCELPOS_LOAD_SECONDS override either. Engines: "rls" (the fast one) and "rls,ekf-aug" (the
// default session configuration).
#include <benchmark/benchmark.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <memory>
#include <mutex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <spdlog/spdlog.h>

#include <grpcpp/grpcpp.h>

#include "accelpos/v1/positioning.grpc.pb.h"
#include "core/io/calibration_json.h"
#include "core/session/session_pipeline.h"
#include "core/sim/simulator.h"
#include "server/sample_batch.h"
#include "server/server.h"
#include "tests/bench/stream_api_servers.h"

namespace accelpos::server {
namespace {

namespace v1 = accelpos::v1;
using Clock = std::chrono::steady_clock;

constexpr size_t kBatch = 50;  // samples per batch (the 1 kHz gateways)
constexpr double kRateHz = 1000.0;
constexpr double kBatchPeriodS = kBatch / kRateHz;

bool Quick() {
  const char* q = std::getenv("ACCELPOS_BENCH_QUICK");
  return q && *q && std::string(q) != "0";
}
int EnvInt(const char* name, int fallback) {
  const char* v = std::getenv(name);
  return v && *v ? std::atoi(v) : fallback;
}
int Sessions() { return EnvInt("ACCELPOS_LOAD_SESSIONS", Quick() ? 20 : 200); }
int Seconds() { return EnvInt("ACCELPOS_LOAD_SECONDS", Quick() ? 5 : 60); }
// Seconds of the recording each saturation stream (and each in-process pipeline) pushes: long
// enough that session start-up (SG coefficients, the sensor set's calibration row) is a small
// part of the window, and the same data on both sides of the ratio.
int SaturationSeconds() { return Quick() ? 30 : 60; }
// Saturation streams per worker: enough that the window until the first one finishes is not a
// few ms.
constexpr int kSaturationStreamsPerWorker = 16;
// Paced streams start at one of kStartGroups offsets into the recording, Seconds()/kStartGroups
// apart (unless synchronized): gateways connect at any moment of a link's motion, so the few
// costly batches of a session (an EKF warm start at a hold: ~1 ms against ~0.1 ms) do not fall
// on every session in the same 50 ms. The synchronized variant (every stream the same samples
// at the same time) is the worst case and is measured too.
constexpr int kStartGroups = 10;
double StartOffsetS(int group) { return group * static_cast<double>(Seconds()) / kStartGroups; }

const sim::SimulationOutput& Data() {
  static const sim::SimulationOutput out = [] {
    sim::ScenarioOptions o;
    o.name = "thesis";
    o.seed = 1;
    // 10 s: the simulator's minimum.
    o.duration_s = std::max({10.0, static_cast<double>(Seconds()) + StartOffsetS(kStartGroups - 1),
                             static_cast<double>(SaturationSeconds())});
    auto s = sim::Simulate(o);
    return s.ok() ? std::move(s).value() : sim::SimulationOutput{};
  }();
  return out;
}

// Batches 1..B of `seconds` of the recording from `offset_s` on (shared by the streams that
// start there: same seqs).
std::vector<v1::GatewayMessage> MakeBatches(double seconds, double offset_s = 0.0) {
  const auto& samples = Data().recording.samples;
  const size_t first = static_cast<size_t>(offset_s * kRateHz);
  const size_t n = std::min(samples.size(), first + static_cast<size_t>(seconds * kRateHz));
  std::vector<v1::GatewayMessage> out;
  for (size_t begin = first; begin + kBatch <= n; begin += kBatch) {
    v1::GatewayMessage m;
    v1::SampleBatch* b = m.mutable_batch();
    b->set_seq(out.size() + 1);
    for (size_t i = begin; i < begin + kBatch; ++i) server::AppendSample(samples[i], b);
    out.push_back(std::move(m));
  }
  return out;
}

double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return std::nan("");
  std::sort(v.begin(), v.end());
  const double pos = q * static_cast<double>(v.size() - 1);
  const size_t i = static_cast<size_t>(pos);
  const double f = pos - static_cast<double>(i);
  return i + 1 < v.size() ? v[i] * (1 - f) + v[i + 1] * f : v[i];
}

// One gateway: a client callback reactor with one write outstanding; `due` batches may be
// sent (paced mode raises it with time; unpaced: all of them at once).
class Gateway final : public grpc::ClientBidiReactor<v1::GatewayMessage, v1::ServerMessage> {
 public:
  Gateway(v1::PositioningService::Stub* stub, const std::vector<v1::GatewayMessage>* batches,
          const std::string& sensor_set, const std::vector<std::string>& engines,
          double half_window_s, double t0_s)
      : batches_(batches), sent_(batches->size()), half_window_s_(half_window_s), t0_s_(t0_s) {
    v1::SessionOpen* o = open_.mutable_open();
    o->set_sensor_set(sensor_set);
    o->set_units(Data().recording.header.units == RawUnits::kVolts ? v1::UNITS_VOLTS
                                                                   : v1::UNITS_SI);
    o->set_nominal_rate_hz(kRateHz);
    o->set_create_sensor_set(true);
    for (const auto& e : engines) o->add_engines(e);
    o->set_calibration_json(CalibrationToJson(Data().true_calibration));
    close_.mutable_close();
    stub->async()->Stream(&context_, this);
    writing_ = true;
    StartWrite(&open_);
    StartRead(&in_);
    StartCall();
  }

  void AllowUpTo(size_t due) {
    std::lock_guard<std::mutex> lock(mu_);
    if (due <= due_) return;
    due_ = std::min(due, batches_->size());
    WriteNextLocked();
  }

  void OnWriteDone(bool ok) override {
    std::lock_guard<std::mutex> lock(mu_);
    writing_ = false;
    if (!ok) return;
    WriteNextLocked();
  }

  void OnReadDone(bool ok) override {
    if (!ok) return;
    const auto now = Clock::now();
    if (in_.has_opened()) opened_.store(true, std::memory_order_release);
    if (in_.has_rejected()) ++rejected_;
    if (in_.has_ack()) acked_.store(in_.ack().applied_seq(), std::memory_order_relaxed);
    if (in_.has_estimate()) {
      // The batch that held the estimate's sample: its index from the sample time.
      const double k = std::floor((in_.estimate().t_s() - t0_s_) * kRateHz / kBatch + 1e-6);
      if (k >= 0 && k < static_cast<double>(sent_.size())) {
        std::lock_guard<std::mutex> lock(mu_);
        const auto at = sent_[static_cast<size_t>(k)];
        if (at != Clock::time_point{}) {
          latencies_s_.push_back(std::chrono::duration<double>(now - at).count() - half_window_s_);
        }
      }
    }
    StartRead(&in_);
  }

  void OnDone(const grpc::Status& s) override {
    std::lock_guard<std::mutex> lock(mu_);
    status_ = s;
    done_ = true;
    cv_.notify_all();
  }

  // Waits for the end of the call (the server answers the close).
  grpc::Status Await() {
    std::unique_lock<std::mutex> lock(mu_);
    cv_.wait(lock, [this] { return done_; });
    return status_;
  }
  bool finished_sending() {
    std::lock_guard<std::mutex> lock(mu_);
    return next_ == batches_->size();
  }
  std::uint64_t acked() const { return acked_.load(std::memory_order_relaxed); }
  bool opened() const { return opened_.load(std::memory_order_acquire); }
  bool ended() {
    std::lock_guard<std::mutex> lock(mu_);
    return done_;
  }
  int rejected() const { return rejected_.load(); }
  std::vector<double> latencies() {
    std::lock_guard<std::mutex> lock(mu_);
    return latencies_s_;
  }
  void Cancel() { context_.TryCancel(); }

 private:
  void WriteNextLocked() {
    if (writing_ || done_) return;
    if (next_ < due_) {
      sent_[next_] = Clock::now();
      writing_ = true;
      StartWrite(&(*batches_)[next_++]);
    } else if (next_ == batches_->size() && !close_sent_) {
      close_sent_ = true;
      writing_ = true;
      StartWriteLast(&close_, grpc::WriteOptions());
    }
  }

  const std::vector<v1::GatewayMessage>* batches_;
  grpc::ClientContext context_;
  v1::GatewayMessage open_, close_;
  v1::ServerMessage in_;
  std::mutex mu_;
  std::condition_variable cv_;
  std::vector<Clock::time_point> sent_;
  std::vector<double> latencies_s_;
  size_t next_ = 0, due_ = 0;
  bool writing_ = false, close_sent_ = false, done_ = false;
  grpc::Status status_;
  std::atomic<std::uint64_t> acked_{0};
  std::atomic<bool> opened_{false};
  std::atomic<int> rejected_{0};
  double half_window_s_, t0_s_;
};

std::vector<std::string> Split(const std::string& s) {
  std::vector<std::string> out;
  size_t at = 0;
  while (at <= s.size()) {
    const size_t comma = std::min(s.find(',', at), s.size());
    out.push_back(s.substr(at, comma - at));
    at = comma + 1;
  }
  return out;
}

// (1): in-process throughput of `threads` threads running the same pipeline on the data:
// samples per wall second, and per CPU second of this process (which runs nothing else then).
struct InProcessRate {
  double samples_per_s = 0.0;
  double samples_per_cpu_s = 0.0;
};

// CPU seconds of this process: in phases (2) and (3) the server alone (the gateways are a
// child process and the benchmark thread blocks on its pipe).
double ProcessCpuS() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

// A session pipeline with `engines` on the recording's calibration, units and channels: the
// same one in-process and in the minimal servers of (4), so their ratio compares like with like.
Result<std::unique_ptr<session::SessionPipeline>> NewPipeline(
    const std::vector<positioning::EngineKind>& engines) {
  const auto& sim = Data();
  session::SessionOptions options;
  options.engines = engines;
  return session::SessionPipeline::Create(sim.true_calibration, sim.recording.header.units,
                                          sim.recording.header.channels, kRateHz, options);
}

// `interleaved` sessions per thread, each fed one batch in turn (1: one session at a time, hot
// in the cache; 16: what each of the saturation phase's workers holds, 16 streams per worker,
// so that the ratio against it leaves out the cache misses of many sessions per core, which
// are not the service layer's).
InProcessRate InProcess(const std::vector<positioning::EngineKind>& engines, int threads,
                        double seconds, int interleaved = 1) {
  const auto& samples = Data().recording.samples;
  const size_t n = std::min(samples.size(), static_cast<size_t>(SaturationSeconds() * kRateHz));
  std::atomic<std::uint64_t> total{0};
  const double cpu_start_s = ProcessCpuS();
  const auto start = Clock::now();
  const auto stop = start + std::chrono::duration<double>(seconds);
  std::vector<std::thread> pool;
  pool.reserve(static_cast<size_t>(threads));
  for (int t = 0; t < threads; ++t) {
    pool.emplace_back([&] {
      while (Clock::now() < stop) {
        std::vector<std::unique_ptr<session::SessionPipeline>> pipelines;
        pipelines.reserve(static_cast<size_t>(interleaved));
        for (int k = 0; k < interleaved; ++k) {
          auto p = NewPipeline(engines);
          if (!p.ok()) return;
          pipelines.push_back(std::move(p).value());
        }
        for (size_t i = 0; i + kBatch <= n && Clock::now() < stop; i += kBatch) {
          for (auto& p : pipelines) {
            if (!p->Push(samples.data() + i, kBatch, nullptr).ok()) return;
            total.fetch_add(kBatch, std::memory_order_relaxed);
          }
        }
      }
    });
  }
  for (auto& t : pool) t.join();
  const double wall_s = std::chrono::duration<double>(Clock::now() - start).count();
  const double cpu_s = ProcessCpuS() - cpu_start_s;
  const auto done = static_cast<double>(total.load());
  return {done / wall_s, done / cpu_s};
}

// The two in-process rates the ratios divide by, measured one after the other in the same run.
struct InProcessRates {
  InProcessRate one_at_a_time;
  InProcessRate interleaved;  // kSaturationStreamsPerWorker sessions per thread
};

InProcessRates MeasureInProcess(const std::vector<positioning::EngineKind>& engines, int threads) {
  const double seconds = Quick() ? 2.0 : 5.0;
  return {InProcess(engines, threads, seconds),
          InProcess(engines, threads, seconds, kSaturationStreamsPerWorker)};
}

// CPU seconds (user + system) of process `pid`, from /proc/PID/stat fields 14 and 15.
double ChildCpuS(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/stat");
  std::string line;
  std::getline(in, line);
  const size_t paren = line.rfind(')');
  if (paren == std::string::npos) return std::nan("");
  std::istringstream fields(line.substr(paren + 2));
  std::string field;
  double utime = 0, stime = 0;
  for (int k = 3; k <= 15 && fields >> field; ++k) {
    if (k == 14) utime = std::stod(field);
    if (k == 15) stime = std::stod(field);
  }
  return (utime + stime) / static_cast<double>(sysconf(_SC_CLK_TCK));
}

double LoadAverage() {
  double l[3] = {0, 0, 0};
  return getloadavg(l, 3) > 0 ? l[0] : std::nan("");
}

// ---- The gateways' process ------------------------------------------------------------------
// The load generator runs as a child process (this program re-executed with --gateway-child),
// so the server's CPU time is this process's and the service-cost ratio can be given per CPU
// second as well as per wall second. Protocol, one line each way: the child prints "open" once
// every stream has its SessionOpened, waits for "go" on stdin, prints "first" (saturation
// mode) when the first stream has all its batches applied, and "done REJECTED FAILED P50 P99
// MAX" (gateway latencies, ms) when every stream has ended.
int GatewayChild(int argc, char** argv) {
  if (argc != 7) {
    std::fprintf(stderr,
                 "usage: %s --gateway-child ADDRESS ENGINES PREFIX "
                 "paced|paced-synchronized|saturate N\n",
                 argv[0]);
    return 2;
  }
  const std::string address = argv[2];
  const std::vector<std::string> engine_names = Split(argv[3]);
  const std::string prefix = argv[4];
  const std::string mode = argv[5];
  const bool saturate = mode == "saturate";
  const int count = std::atoi(argv[6]);
  const double half_window_s = 0.5 * (positioning::EngineRunOptions{}.sg_window_s - 1 / kRateHz);
  const int groups = mode == "paced" ? kStartGroups : 1;
  std::vector<std::vector<v1::GatewayMessage>> batches_of_group;
  batches_of_group.reserve(static_cast<size_t>(groups));
  for (int g = 0; g < groups; ++g) {
    batches_of_group.push_back(
        MakeBatches(saturate ? SaturationSeconds() : Seconds(), StartOffsetS(g)));
  }
  const auto& batches = batches_of_group.front();  // every group has as many

  grpc::ChannelArguments args;
  args.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);
  auto channel = grpc::CreateCustomChannel(address, grpc::InsecureChannelCredentials(), args);
  auto stub = v1::PositioningService::NewStub(channel);
  std::vector<std::unique_ptr<Gateway>> gateways;
  for (int i = 0; i < count; ++i) {
    const int g = i % groups;
    gateways.push_back(std::make_unique<Gateway>(
        stub.get(), &batches_of_group[g], prefix + std::to_string(i), engine_names, half_window_s,
        batches_of_group[g].front().batch().t_s(0)));
  }
  for (bool all_open = false; !all_open;) {
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
    all_open = std::all_of(gateways.begin(), gateways.end(),
                           [](const auto& g) { return g->opened() || g->ended(); });
  }
  std::printf("open\n");
  std::fflush(stdout);
  std::string command;
  if (!std::getline(std::cin, command) || command != "go") return 1;

  if (saturate) {
    for (auto& g : gateways) g->AllowUpTo(batches.size());
    // Until the first stream has everything applied: all streams busy all along.
    for (bool first_done = false; !first_done;) {
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
      for (auto& g : gateways) first_done |= g->acked() == batches.size() || g->ended();
    }
    std::printf("first\n");
    std::fflush(stdout);
  } else {
    const auto paced_start = Clock::now();
    for (bool all_sent = false; !all_sent;) {
      all_sent = true;
      const double now_s = std::chrono::duration<double>(Clock::now() - paced_start).count();
      for (int i = 0; i < count; ++i) {
        // Stream i's batch k is complete at k + 1 periods plus its phase (spread over a period).
        const double phase_s = kBatchPeriodS * i / count;
        const double due = std::floor((now_s - phase_s) / kBatchPeriodS);
        auto& g = *gateways[static_cast<size_t>(i)];
        if (due > 0) g.AllowUpTo(static_cast<size_t>(due));
        all_sent &= g.finished_sending() || g.ended();
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
  }
  int rejected = 0;
  int failed = 0;
  std::vector<double> latency_s;
  for (auto& g : gateways) {
    if (!g->Await().ok()) ++failed;
    rejected += g->rejected();
    const auto l = g->latencies();
    latency_s.insert(latency_s.end(), l.begin(), l.end());
  }
  std::printf("done %d %d %.6g %.6g %.6g\n", rejected, failed, 1e3 * Quantile(latency_s, 0.5),
              1e3 * Quantile(latency_s, 0.99), 1e3 * Quantile(latency_s, 1.0));
  std::fflush(stdout);
  return 0;
}

// The parent's end of a gateway child: its pid and a line pipe each way.
class GatewayProcess {
 public:
  // Empty `error()` when it started.
  GatewayProcess(const std::string& address, const std::string& engines_csv,
                 const std::string& prefix, const std::string& mode, int count) {
    int to_child[2], from_child[2];
    if (pipe(to_child) != 0 || pipe(from_child) != 0) {
      error_ = "pipe failed";
      return;
    }
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_adddup2(&actions, to_child[0], STDIN_FILENO);
    posix_spawn_file_actions_adddup2(&actions, from_child[1], STDOUT_FILENO);
    posix_spawn_file_actions_addclose(&actions, to_child[1]);
    posix_spawn_file_actions_addclose(&actions, from_child[0]);
    const std::string count_s = std::to_string(count);
    std::vector<std::string> args = {
        "/proc/self/exe", "--gateway-child", address, engines_csv, prefix, mode, count_s};
    std::vector<char*> argv;
    argv.reserve(args.size() + 1);
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    // posix_spawn, not fork: this process has gRPC's threads, and the child execs at once.
    const int rc = posix_spawn(&pid_, "/proc/self/exe", &actions, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&actions);
    close(to_child[0]);
    close(from_child[1]);
    to_child_ = to_child[1];
    from_child_ = fdopen(from_child[0], "r");
    if (rc != 0) error_ = "posix_spawn failed";
  }
  ~GatewayProcess() {
    if (to_child_ >= 0) close(to_child_);
    if (from_child_) std::fclose(from_child_);
    if (pid_ > 0) waitpid(pid_, nullptr, 0);
  }
  GatewayProcess(const GatewayProcess&) = delete;
  GatewayProcess& operator=(const GatewayProcess&) = delete;

  const std::string& error() const { return error_; }
  pid_t pid() const { return pid_; }
  // The child's next line, which must start with `word` (else error() says what came).
  std::string Expect(const std::string& word) {
    char line[512];
    if (!error_.empty()) return {};
    if (!from_child_ || !std::fgets(line, sizeof line, from_child_)) {
      error_ = "the gateway process ended before '" + word + "'";
      return {};
    }
    std::string s(line);
    if (s.rfind(word, 0) != 0) error_ = "the gateway process said '" + s + "', not " + word;
    return s;
  }
  void Go() {
    if (write(to_child_, "go\n", 3) != 3) error_ = "cannot write to the gateway process";
  }

 private:
  pid_t pid_ = -1;
  int to_child_ = -1;
  FILE* from_child_ = nullptr;
  std::string error_;
};

struct ChildSummary {
  int rejected = 0, failed = 0;
  double p50_ms = 0, p99_ms = 0, max_ms = 0;
};
ChildSummary ParseDone(const std::string& line) {
  ChildSummary c;
  std::istringstream in(line.substr(4));
  in >> c.rejected >> c.failed >> c.p50_ms >> c.p99_ms >> c.max_ms;
  return c;
}

// Phases (2) and (3) against a server at `address`; `samples` reads its samples processed.
struct LoadFigures {
  ChildSummary paced;
  double paced_s = 0, paced_samples = 0, paced_server_cpu_s = 0;
  double sat_s = 0, sat_server_cpu_s = 0, sat_gateway_cpu_s = 0;
  std::uint64_t sat_samples = 0;
  std::string error;  // empty when both ran
};
LoadFigures RunLoad(const std::string& address, const std::function<std::uint64_t()>& samples,
                    const std::string& engines_csv, const std::string& prefix, bool synchronized,
                    int sessions, int streams) {
  LoadFigures f;
  {
    GatewayProcess gateways(address, engines_csv, "load-" + prefix,
                            synchronized ? "paced-synchronized" : "paced", sessions);
    gateways.Expect("open");
    const std::uint64_t samples_before = samples();
    const double cpu_before_s = ProcessCpuS();
    const auto paced_start = Clock::now();
    gateways.Go();
    f.paced = ParseDone(gateways.Expect("done"));
    f.paced_s = std::chrono::duration<double>(Clock::now() - paced_start).count();
    f.paced_server_cpu_s = ProcessCpuS() - cpu_before_s;
    f.paced_samples = static_cast<double>(samples() - samples_before);
    if (!gateways.error().empty()) {
      f.error = gateways.error();
      return f;
    }
  }
  // (3) saturation. Steady state: every stream is opened (for the real server: its sensor set
  // and calibration stored in SQLite) before the clock starts; the in-process side has no
  // database to wait for.
  GatewayProcess gateways(address, engines_csv, "sat-" + prefix, "saturate", streams);
  gateways.Expect("open");
  const std::uint64_t sat_before = samples();
  const double cpu_before_s = ProcessCpuS();
  const double child_before_s = ChildCpuS(gateways.pid());
  const auto sat_start = Clock::now();
  gateways.Go();
  gateways.Expect("first");
  f.sat_s = std::chrono::duration<double>(Clock::now() - sat_start).count();
  f.sat_samples = samples() - sat_before;
  f.sat_server_cpu_s = ProcessCpuS() - cpu_before_s;
  f.sat_gateway_cpu_s = ChildCpuS(gateways.pid()) - child_before_s;
  gateways.Expect("done");
  f.error = gateways.error();
  return f;
}

// The counters both benchmarks report from a LoadFigures.
void ReportLoad(benchmark::State& state, const LoadFigures& f, const InProcessRates& rates) {
  const InProcessRate& in_process = rates.one_at_a_time;
  state.counters["rejected_batches"] = f.paced.rejected;
  state.counters["failed_streams"] = f.paced.failed;
  state.counters["paced_samples_per_s"] = f.paced_samples / f.paced_s;
  state.counters["paced_server_cores_busy"] = f.paced_server_cpu_s / f.paced_s;
  state.counters["gateway_latency_p50_ms"] = f.paced.p50_ms;
  state.counters["gateway_latency_p99_ms"] = f.paced.p99_ms;
  state.counters["gateway_latency_max_ms"] = f.paced.max_ms;
  const double server_rate = static_cast<double>(f.sat_samples) / f.sat_s;
  const double server_rate_per_cpu_s = static_cast<double>(f.sat_samples) / f.sat_server_cpu_s;
  state.counters["in_process_samples_per_s"] = in_process.samples_per_s;
  state.counters["in_process_samples_per_cpu_s"] = in_process.samples_per_cpu_s;
  state.counters["server_samples_per_s"] = server_rate;
  state.counters["server_samples_per_cpu_s"] = server_rate_per_cpu_s;
  // Per wall second: the gateways share the cores, so this counts their cost too.
  state.counters["service_cost_ratio"] = server_rate / in_process.samples_per_s;
  // Per CPU second of the server alone: what the service layer costs (issue #7).
  state.counters["service_cost_ratio_cpu"] = server_rate_per_cpu_s / in_process.samples_per_cpu_s;
  // The same against sessions interleaved as the saturation's workers hold them: what is left
  // is the transport, the hand-offs and the server's own work, not the many sessions' caches.
  state.counters["in_process_interleaved_samples_per_cpu_s"] = rates.interleaved.samples_per_cpu_s;
  state.counters["service_cost_ratio_cpu_interleaved"] =
      server_rate_per_cpu_s / rates.interleaved.samples_per_cpu_s;
  state.counters["saturation_server_cores_busy"] = f.sat_server_cpu_s / f.sat_s;
  state.counters["saturation_gateway_cores_busy"] = f.sat_gateway_cpu_s / f.sat_s;
  state.counters["load_average_1m"] = LoadAverage();
  state.SetIterationTime(f.paced_s + f.sat_s);
}

std::vector<positioning::EngineKind> Engines(const std::string& engines_csv) {
  std::vector<positioning::EngineKind> engines;
  for (const auto& e : Split(engines_csv)) engines.push_back(*positioning::ParseEngineKind(e));
  return engines;
}
int Workers() { return std::max(1, static_cast<int>(std::thread::hardware_concurrency())); }

void BM_ServiceLoad(benchmark::State& state, const std::string& engines_csv, bool synchronized) {
  spdlog::set_level(spdlog::level::warn);  // no line per session
  if (Data().recording.samples.empty()) {
    state.SkipWithError("simulation failed");
    return;
  }
  const auto engines = Engines(engines_csv);
  const int sessions = Sessions();
  const int workers = Workers();

  for (auto _ : state) {
    const InProcessRates in_process = MeasureInProcess(engines, workers);

    const auto dir = std::filesystem::temp_directory_path() /
                     ("accelpos_service_load_" + std::to_string(::getpid()));
    std::filesystem::remove_all(dir);
    std::filesystem::create_directories(dir);
    ServerConfig config;
    config.listen_address = "127.0.0.1:0";
    config.database_path = (dir / "load.sqlite").string();
    config.max_sessions = std::max(config.max_sessions, 2 * sessions + 64);
    auto started = AccelposServer::Start(config);
    if (!started.ok()) {
      state.SkipWithError(started.status().message().c_str());
      return;
    }
    auto server = std::move(started).value();
    const LoadFigures f = RunLoad(
        server->listen_address(), [&] { return server->metrics().samples(); }, engines_csv,
        engines_csv + "-", synchronized, sessions, kSaturationStreamsPerWorker * workers);
    if (!f.error.empty()) {
      state.SkipWithError(f.error.c_str());
      return;
    }
    const Metrics& m = server->metrics();
    state.counters["sessions"] = sessions;
    state.counters["seconds"] = Seconds();
    state.counters["workers"] = workers;
    // The server's own latency histogram (paced phase and the saturation's few estimates).
    state.counters["estimates"] = static_cast<double>(m.estimates_written());
    state.counters["latency_p50_ms"] = 1e3 * m.EstimateLatencyQuantile(0.5);
    state.counters["latency_p99_ms"] = 1e3 * m.EstimateLatencyQuantile(0.99);
    state.counters["latency_max_ms"] = 1e3 * m.estimate_latency_max_s();
    ReportLoad(state, f, in_process);
    server->Shutdown(std::chrono::milliseconds(2000));
    server.reset();
    std::filesystem::remove_all(dir);
  }
}

// (4) The API comparison (stream_api_servers.h): the same phases against a minimal server on
// the callback or the async API, doing only the hot path's work. Latencies are the gateways'.
void BM_StreamApi(benchmark::State& state, bench::StreamApi api, const std::string& engines_csv) {
  if (Data().recording.samples.empty()) {
    state.SkipWithError("simulation failed");
    return;
  }
  const auto engines = Engines(engines_csv);
  const int workers = Workers();
  bench::PipelineFactory factory = [engines](const v1::SessionOpen&) {
    return NewPipeline(engines);
  };
  for (auto _ : state) {
    const InProcessRates in_process = MeasureInProcess(engines, workers);
    auto started = bench::StartStreamApiServer(api, workers, factory);
    if (!started.ok()) {
      state.SkipWithError(started.status().message().c_str());
      return;
    }
    auto server = std::move(started).value();
    const std::string prefix =
        std::string(api == bench::StreamApi::kAsync ? "async-" : "callback-") + engines_csv + "-";
    const LoadFigures f = RunLoad(
        server->address(), [&] { return server->samples(); }, engines_csv, prefix,
        /*synchronized=*/false, Sessions(), kSaturationStreamsPerWorker * workers);
    if (!f.error.empty()) {
      state.SkipWithError(f.error.c_str());
      return;
    }
    state.counters["sessions"] = Sessions();
    state.counters["seconds"] = Seconds();
    state.counters["workers"] = workers;
    ReportLoad(state, f, in_process);
    server->Shutdown();
  }
}

BENCHMARK_CAPTURE(BM_ServiceLoad, rls, std::string("rls"), false)
    ->Iterations(1)
    ->UseManualTime()
    ->Unit(benchmark::kSecond);
BENCHMARK_CAPTURE(BM_ServiceLoad, rls_ekf_aug, std::string("rls,ekf-aug"), false)
    ->Iterations(1)
    ->UseManualTime()
    ->Unit(benchmark::kSecond);
// The worst case: every stream sends the same samples in the same 50 ms.
BENCHMARK_CAPTURE(BM_ServiceLoad, rls_ekf_aug_synchronized, std::string("rls,ekf-aug"), true)
    ->Iterations(1)
    ->UseManualTime()
    ->Unit(benchmark::kSecond);

BENCHMARK_CAPTURE(BM_StreamApi, callback_rls, bench::StreamApi::kCallback, std::string("rls"))
    ->Iterations(1)
    ->UseManualTime()
    ->Unit(benchmark::kSecond);
BENCHMARK_CAPTURE(BM_StreamApi, async_rls, bench::StreamApi::kAsync, std::string("rls"))
    ->Iterations(1)
    ->UseManualTime()
    ->Unit(benchmark::kSecond);
BENCHMARK_CAPTURE(BM_StreamApi, callback_rls_ekf_aug, bench::StreamApi::kCallback,
                  std::string("rls,ekf-aug"))
    ->Iterations(1)
    ->UseManualTime()
    ->Unit(benchmark::kSecond);
BENCHMARK_CAPTURE(BM_StreamApi, async_rls_ekf_aug, bench::StreamApi::kAsync,
                  std::string("rls,ekf-aug"))
    ->Iterations(1)
    ->UseManualTime()
    ->Unit(benchmark::kSecond);

}  // namespace
}  // namespace accelpos::server

int main(int argc, char** argv) {
  if (argc > 1 && std::string(argv[1]) == "--gateway-child") {
    return accelpos::server::GatewayChild(argc, argv);
  }
  benchmark::AddCustomContext("accelpos_build_type", ACCELPOS_BUILD_TYPE);
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
