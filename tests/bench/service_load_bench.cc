// The service's load benchmark (issue #7 "Speed"): the real server in-process on a loopback
// port (its SQLite file in the temp folder), and N gateway streams on the same machine.
//
// 1. In-process pipeline throughput: `workers` threads (one per core, as the server's pool)
//    each pushing the recording through fresh SessionPipelines, batches of 50; samples/s.
// 2. Paced load: N sessions at 1 kHz in batches of 50 (one batch per 50 ms each, the streams'
//    phases spread over the 50 ms) for D seconds. Reports rejected batches (target 0) and the
//    sample-to-estimate latency per service.md "Measures" (the server's own histogram: receipt
//    of the batch holding the estimate's sample to the estimate's write, minus half the SG
//    window; p50/p99 interpolated in the histogram's buckets, max exact; target p99 < 50 ms),
//    and the same measured by the gateways (send of that batch to the estimate's arrival,
//    minus the half window; raw values, exact quantiles).
// 3. Saturation: S streams (16 per worker) sending unpaced (as fast as flow control lets them);
//    the server's samples/s until the first stream finishes, and its ratio to (1): the
//    service-cost ratio (target >= 0.6).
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
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <unistd.h>

#include <spdlog/spdlog.h>

#include <grpcpp/grpcpp.h>

#include "accelpos/v1/positioning.grpc.pb.h"
#include "core/io/calibration_json.h"
#include "core/session/session_pipeline.h"
#include "core/sim/simulator.h"
#include "server/sample_batch.h"
#include "server/server.h"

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

const sim::SimulationOutput& Data() {
  static const sim::SimulationOutput out = [] {
    sim::ScenarioOptions o;
    o.name = "thesis";
    o.seed = 1;
    o.duration_s = std::max(10.0, static_cast<double>(Seconds()));  // the simulator's minimum
    auto s = sim::Simulate(o);
    return s.ok() ? std::move(s).value() : sim::SimulationOutput{};
  }();
  return out;
}

// Batches 1..B of the recording's first `seconds` (shared by every stream: same seqs).
std::vector<v1::GatewayMessage> MakeBatches(double seconds) {
  const auto& samples = Data().recording.samples;
  const size_t n = std::min(samples.size(), static_cast<size_t>(seconds * kRateHz));
  std::vector<v1::GatewayMessage> out;
  for (size_t begin = 0; begin + kBatch <= n; begin += kBatch) {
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

// (1): in-process samples/s of `threads` threads running the same pipeline on the data.
double InProcessSamplesPerS(const std::vector<positioning::EngineKind>& engines, int threads,
                            double seconds) {
  const auto& sim = Data();
  const auto& samples = sim.recording.samples;
  const size_t n = std::min(samples.size(), static_cast<size_t>(Seconds() * kRateHz));
  session::SessionOptions options;
  options.engines = engines;
  std::atomic<std::uint64_t> total{0};
  const auto start = Clock::now();
  const auto stop = start + std::chrono::duration<double>(seconds);
  std::vector<std::thread> pool;
  for (int t = 0; t < threads; ++t) {
    pool.emplace_back([&] {
      while (Clock::now() < stop) {
        auto p = session::SessionPipeline::Create(sim.true_calibration, sim.recording.header.units,
                                                  sim.recording.header.channels, kRateHz, options);
        if (!p.ok()) return;
        for (size_t i = 0; i + kBatch <= n && Clock::now() < stop; i += kBatch) {
          if (!(*p)->Push(samples.data() + i, kBatch, nullptr).ok()) return;
          total.fetch_add(kBatch, std::memory_order_relaxed);
        }
      }
    });
  }
  for (auto& t : pool) t.join();
  return static_cast<double>(total.load()) /
         std::chrono::duration<double>(Clock::now() - start).count();
}

double LoadAverage() {
  double l[3] = {0, 0, 0};
  return getloadavg(l, 3) > 0 ? l[0] : std::nan("");
}

void BM_ServiceLoad(benchmark::State& state, const std::string& engines_csv) {
  spdlog::set_level(spdlog::level::warn);  // no line per session
  const auto& sim = Data();
  if (sim.recording.samples.empty()) {
    state.SkipWithError("simulation failed");
    return;
  }
  const std::vector<std::string> engine_names = Split(engines_csv);
  std::vector<positioning::EngineKind> engines;
  for (const auto& e : engine_names) engines.push_back(*positioning::ParseEngineKind(e));
  const int sessions = Sessions();
  const int seconds = Seconds();
  const int workers = std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
  const double half_window_s = 0.5 * (positioning::EngineRunOptions{}.sg_window_s - 1 / kRateHz);
  const double t0_s = sim.recording.samples.front().t_s;

  for (auto _ : state) {
    const double in_process = InProcessSamplesPerS(engines, workers, Quick() ? 2.0 : 5.0);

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
    grpc::ChannelArguments args;
    args.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);
    auto channel = grpc::CreateCustomChannel(server->listen_address(),
                                             grpc::InsecureChannelCredentials(), args);
    auto stub = v1::PositioningService::NewStub(channel);

    // (2) paced.
    const auto batches = MakeBatches(seconds);
    std::vector<std::unique_ptr<Gateway>> gateways;
    for (int i = 0; i < sessions; ++i) {
      gateways.push_back(std::make_unique<Gateway>(stub.get(), &batches,
                                                   "load-" + engines_csv + "-" + std::to_string(i),
                                                   engine_names, half_window_s, t0_s));
    }
    const auto paced_start = Clock::now();
    const std::uint64_t samples_before = server->metrics().samples();
    for (bool all_sent = false; !all_sent;) {
      all_sent = true;
      const double now_s = std::chrono::duration<double>(Clock::now() - paced_start).count();
      for (int i = 0; i < sessions; ++i) {
        // Stream i's batch k is complete at k + 1 periods plus its phase (spread over a period).
        const double phase_s = kBatchPeriodS * i / sessions;
        const double due = std::floor((now_s - phase_s) / kBatchPeriodS);
        if (due > 0) gateways[static_cast<size_t>(i)]->AllowUpTo(static_cast<size_t>(due));
        all_sent &= gateways[static_cast<size_t>(i)]->finished_sending();
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    int rejected = 0;
    int failed = 0;
    std::vector<double> client_latency;
    for (auto& g : gateways) {
      if (!g->Await().ok()) ++failed;
      rejected += g->rejected();
      const auto l = g->latencies();
      client_latency.insert(client_latency.end(), l.begin(), l.end());
    }
    const double paced_s = std::chrono::duration<double>(Clock::now() - paced_start).count();
    const double paced_samples = static_cast<double>(server->metrics().samples() - samples_before);
    const Metrics& m = server->metrics();
    state.counters["sessions"] = sessions;
    state.counters["seconds"] = seconds;
    state.counters["workers"] = workers;
    state.counters["rejected_batches"] = rejected;
    state.counters["failed_streams"] = failed;
    state.counters["paced_samples_per_s"] = paced_samples / paced_s;
    state.counters["estimates"] = static_cast<double>(m.estimates_written());
    state.counters["latency_p50_ms"] = 1e3 * m.EstimateLatencyQuantile(0.5);
    state.counters["latency_p99_ms"] = 1e3 * m.EstimateLatencyQuantile(0.99);
    state.counters["latency_max_ms"] = 1e3 * m.estimate_latency_max_s();
    state.counters["gateway_latency_p50_ms"] = 1e3 * Quantile(client_latency, 0.5);
    state.counters["gateway_latency_p99_ms"] = 1e3 * Quantile(client_latency, 0.99);
    state.counters["gateway_latency_max_ms"] = 1e3 * Quantile(client_latency, 1.0);
    gateways.clear();

    // (3) saturation.
    // Enough streams that the window until the first one finishes is not a few milliseconds.
    const int streams = 16 * workers;
    const auto all = MakeBatches(static_cast<double>(Data().recording.samples.size()) / kRateHz);
    const std::uint64_t sat_before = server->metrics().samples();
    const auto sat_start = Clock::now();
    for (int i = 0; i < streams; ++i) {
      gateways.push_back(std::make_unique<Gateway>(stub.get(), &all,
                                                   "sat-" + engines_csv + "-" + std::to_string(i),
                                                   engine_names, half_window_s, t0_s));
      gateways.back()->AllowUpTo(all.size());
    }
    // Until the first stream has everything applied: all streams busy all along.
    double sat_s = 0;
    std::uint64_t sat_samples = 0;
    for (bool first_done = false; !first_done;) {
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
      for (auto& g : gateways) first_done |= g->acked() == all.size();
      sat_s = std::chrono::duration<double>(Clock::now() - sat_start).count();
      sat_samples = server->metrics().samples() - sat_before;
    }
    for (auto& g : gateways) g->Await();
    const double server_rate = static_cast<double>(sat_samples) / sat_s;
    state.counters["in_process_samples_per_s"] = in_process;
    state.counters["server_samples_per_s"] = server_rate;
    state.counters["service_cost_ratio"] = server_rate / in_process;
    state.counters["load_average_1m"] = LoadAverage();
    state.SetIterationTime(paced_s + sat_s);
    gateways.clear();
    server->Shutdown(std::chrono::milliseconds(2000));
    server.reset();
    std::filesystem::remove_all(dir);
  }
}

BENCHMARK_CAPTURE(BM_ServiceLoad, rls, std::string("rls"))
    ->Iterations(1)
    ->UseManualTime()
    ->Unit(benchmark::kSecond);
BENCHMARK_CAPTURE(BM_ServiceLoad, rls_ekf_aug, std::string("rls,ekf-aug"))
    ->Iterations(1)
    ->UseManualTime()
    ->Unit(benchmark::kSecond);

}  // namespace
}  // namespace accelpos::server
