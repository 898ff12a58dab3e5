// Round trips of every stored type, history, "as of" and pinning, migrations and backup, on
// real SQLite files in a temporary directory.
#include "storage/sqlite_store.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <future>

#include "storage/schema.h"
#include "storage/sqlite_connection.h"
#include "tests/storage/storage_testing.h"

namespace accelpos::storage {
namespace {

using testing::ExampleCalibration;
using testing::ExampleProvenance;
using testing::ExampleSensorSet;
using testing::FakeClock;
using ::testing::HasSubstr;
using testing::TempDir;

class SqliteStoreTest : public ::testing::Test {
 protected:
  void SetUp() override {
    options_.clock = clock_.AsFunction();
    store_ = testing::OpenStoreWithSet(dir_.File("store.db"), options_, "rig");
    ASSERT_NE(store_, nullptr);
  }

  CalibrationVersion OffsetVersion(double offset) {
    CalibrationVersion v;
    v.sensor_set = "rig";
    v.component = "gyro.offset";
    v.value = {{"offset", offset}, {"offset_drift_per_s", 0.0}};
    return v;
  }

  // The version of `component` in force at t (0 if none).
  int InForceAt(const std::string& component, TimeUs t) {
    const auto versions = store_->VersionsInForce("rig", t);
    EXPECT_TRUE(versions.ok()) << versions.status().ToString();
    for (const auto& v : *versions) {
      if (v.component == component) return v.version;
    }
    return 0;
  }

  TempDir dir_;
  FakeClock clock_;
  StoreOptions options_;
  std::unique_ptr<SqliteStore> store_;
};

TEST_F(SqliteStoreTest, SensorSetRoundTrips) {
  const auto got = store_->GetSensorSet("rig");
  ASSERT_TRUE(got.ok()) << got.status().ToString();
  SensorSet expected = ExampleSensorSet("rig");
  expected.created_at_us = expected.updated_at_us = FakeClock::kStart;
  EXPECT_EQ(*got, expected);

  clock_.Set(FakeClock::kStart + 5);
  SensorSet changed = expected;
  changed.description = "moved to lab 3";
  changed.sensors.pop_back();
  ASSERT_TRUE(store_->UpdateSensorSet(changed).ok());
  const auto after = store_->GetSensorSet("rig");
  ASSERT_TRUE(after.ok());
  changed.updated_at_us = FakeClock::kStart + 5;
  EXPECT_EQ(*after, changed);

  EXPECT_EQ(store_->CreateSensorSet(ExampleSensorSet("rig")).code(), StatusCode::kAlreadyExists);
  EXPECT_EQ(store_->GetSensorSet("nope").status().code(), StatusCode::kNotFound);
  SensorSet bad = ExampleSensorSet("bad");
  bad.sensors.push_back({"a9", "x", "y"});
  EXPECT_THAT(store_->CreateSensorSet(bad).message(), HasSubstr("role 'a9'"));
  const auto all = store_->ListSensorSets();
  ASSERT_TRUE(all.ok());
  EXPECT_EQ(all->size(), 1u);
}

TEST_F(SqliteStoreTest, ProposeCalibrationsStoresAllComponentsOrNone) {
  CalibrationVersion sensitivity;
  sensitivity.sensor_set = "rig";
  sensitivity.component = "gyro.sensitivity";
  sensitivity.value = {{"sensitivity_per_rad_s", 1.43}};
  const auto both = store_->ProposeCalibrations({OffsetVersion(2.4), sensitivity});
  ASSERT_TRUE(both.ok()) << both.status().ToString();
  ASSERT_EQ(both->size(), 2u);
  EXPECT_EQ((*both)[0].version, 1);
  EXPECT_EQ((*both)[1].version, 1);
  EXPECT_EQ((*both)[1].status, CalibrationStatus::kProposed);

  // The second component is invalid: the first must not be stored either.
  CalibrationVersion bad = sensitivity;
  bad.value = {{"sensitivity_per_rad_s", 0.0}};
  const auto refused = store_->ProposeCalibrations({OffsetVersion(2.5), bad});
  EXPECT_EQ(refused.status().code(), StatusCode::kInvalidArgument);
  const auto history = store_->CalibrationHistory("rig", "gyro.offset");
  ASSERT_TRUE(history.ok()) << history.status().ToString();
  EXPECT_EQ(history->size(), 1u);
  // A sensor set that does not exist fails inside the transaction: nothing is stored.
  CalibrationVersion elsewhere = OffsetVersion(2.6);
  elsewhere.sensor_set = "nope";
  EXPECT_EQ(store_->ProposeCalibrations({OffsetVersion(2.6), elsewhere}).status().code(),
            StatusCode::kNotFound);
  EXPECT_EQ(store_->CalibrationHistory("rig", "gyro.offset")->size(), 1u);
  EXPECT_EQ(store_->ProposeCalibrations({}).status().code(), StatusCode::kInvalidArgument);
}

TEST_F(SqliteStoreTest, CalibrationVersionRoundTripsWithProvenance) {
  CalibrationVersion v = OffsetVersion(2.40733);
  v.sigma = {{"offset", 0.0004}};
  v.provenance = ExampleProvenance("integral-correction");
  v.recording_file = "rest-2026-01-01.csv";
  v.session_id = "";
  v.created_by = "alice";
  const auto filed = store_->ProposeCalibration(v);
  ASSERT_TRUE(filed.ok()) << filed.status().ToString();
  EXPECT_EQ(filed->version, 1);
  EXPECT_EQ(filed->status, CalibrationStatus::kProposed);
  const auto read = store_->GetCalibrationVersion("rig", "gyro.offset", 1);
  ASSERT_TRUE(read.ok()) << read.status().ToString();
  EXPECT_EQ(*read, *filed);
  EXPECT_EQ(read->provenance, v.provenance);
  EXPECT_EQ(read->created_at_us, FakeClock::kStart);
  EXPECT_FALSE(read->accepted_at_us.has_value());

  // A new value is a new row: version 1 is never overwritten.
  const auto second = store_->ProposeCalibration(OffsetVersion(2.5));
  ASSERT_TRUE(second.ok());
  EXPECT_EQ(second->version, 2);
  const auto again = store_->GetCalibrationVersion("rig", "gyro.offset", 1);
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(again->value, v.value);
}

TEST_F(SqliteStoreTest, BadCalibrationInputsAreRefused) {
  CalibrationVersion v = OffsetVersion(1.0);
  v.component = "gyro.ofset";
  EXPECT_EQ(store_->PutCalibration(v).status().code(), StatusCode::kInvalidArgument);
  v = OffsetVersion(1.0);
  v.sensor_set = "unknown";
  EXPECT_EQ(store_->PutCalibration(v).status().code(), StatusCode::kNotFound);
  v = OffsetVersion(1.0);
  v.value = {{"offset", "two"}};
  EXPECT_THAT(store_->PutCalibration(v).status().message(), HasSubstr("'offset' must be a number"));
  EXPECT_EQ(store_->GetCalibrationVersion("rig", "gyro.offset", 7).status().code(),
            StatusCode::kNotFound);
}

TEST_F(SqliteStoreTest, WholeCalibrationRoundTripsThroughComponents) {
  const Calibration original = ExampleCalibration("rig");
  CalibrationWriteOptions write;
  write.accept = true;
  write.created_by = "admin";
  write.recording_file = "cal.csv";
  const auto versions = store_->StoreCalibration(original, write);
  ASSERT_TRUE(versions.ok()) << versions.status().ToString();
  EXPECT_EQ(versions->size(), 9u);
  const auto current = store_->CurrentCalibration("rig");
  ASSERT_TRUE(current.ok()) << current.status().ToString();
  EXPECT_EQ(*current, original);

  Calibration counts = original;
  counts.raw_units = RawUnits::kCounts;
  EXPECT_EQ(store_->StoreCalibration(counts, write).status().code(),
            StatusCode::kFailedPrecondition);
  EXPECT_EQ(store_->CurrentCalibration("other").status().code(), StatusCode::kNotFound);
}

TEST_F(SqliteStoreTest, ProposedCalibrationIsNotInForceUntilAccepted) {
  const Calibration original = ExampleCalibration("rig");
  ASSERT_TRUE(store_->StoreCalibration(original, {}).ok());
  EXPECT_EQ(store_->CurrentCalibration("rig").status().code(), StatusCode::kNotFound);
  const auto accepted = store_->AcceptCalibration("rig", "gyro.offset", 1, "bob");
  ASSERT_TRUE(accepted.ok()) << accepted.status().ToString();
  EXPECT_EQ(accepted->accepted_by, "bob");
  const auto current = store_->CurrentCalibration("rig");
  ASSERT_TRUE(current.ok());
  ASSERT_TRUE(current->gyro.has_value());
  EXPECT_EQ(current->gyro->offset, original.gyro->offset);
  EXPECT_FALSE(current->accelerometers[0].has_value());
}

TEST_F(SqliteStoreTest, CurrentCalibrationSeesEveryNewCommit) {
  // The current calibration is memoised per reader connection: each commit, by this store
  // or by another connection (another process), must show at once.
  auto other = SqliteStore::Open(dir_.File("store.db"), options_);
  ASSERT_TRUE(other.ok()) << other.status().ToString();
  for (int i = 1; i <= 5; ++i) {
    SqliteStore& writer = i % 2 == 0 ? **other : *store_;
    ASSERT_TRUE(writer.PutCalibration(OffsetVersion(i)).ok());
    for (SqliteStore* reader : {store_.get(), other->get()}) {
      const auto current = reader->CurrentCalibration("rig");
      ASSERT_TRUE(current.ok()) << current.status().ToString();
      EXPECT_EQ(current->gyro->offset, i);
    }
  }
  ASSERT_TRUE(store_->PinCalibration("rig", "gyro.offset", 2).ok());
  EXPECT_EQ((*other)->CurrentCalibration("rig")->gyro->offset, 2.0);
}

TEST_F(SqliteStoreTest, HistoryAsOfAndPinning) {
  const TimeUs t0 = FakeClock::kStart;
  clock_.Set(t0 + 1000);
  ASSERT_TRUE(store_->PutCalibration(OffsetVersion(1.0)).ok());  // v1 accepted at +1000
  clock_.Set(t0 + 2000);
  ASSERT_TRUE(store_->ProposeCalibration(OffsetVersion(2.0)).ok());  // v2 proposed
  clock_.Set(t0 + 3000);
  ASSERT_TRUE(store_->AcceptCalibration("rig", "gyro.offset", 2, "admin").ok());
  clock_.Set(t0 + 4000);
  ASSERT_TRUE(store_->PutCalibration(OffsetVersion(3.0)).ok());  // v3
  clock_.Set(t0 + 5000);
  ASSERT_TRUE(store_->PinCalibration("rig", "gyro.offset", 1).ok());
  clock_.Set(t0 + 6000);
  ASSERT_TRUE(store_->UnpinCalibration("rig", "gyro.offset").ok());

  EXPECT_EQ(InForceAt("gyro.offset", t0 + 999), 0);
  EXPECT_EQ(InForceAt("gyro.offset", t0 + 1000), 1);  // boundary: in force from its time on
  EXPECT_EQ(InForceAt("gyro.offset", t0 + 2500), 1);  // v2 only proposed
  EXPECT_EQ(InForceAt("gyro.offset", t0 + 3000), 2);
  EXPECT_EQ(InForceAt("gyro.offset", t0 + 4500), 3);
  EXPECT_EQ(InForceAt("gyro.offset", t0 + 5500), 1);  // pinned
  EXPECT_EQ(InForceAt("gyro.offset", t0 + 6500), 3);  // unpinned
  EXPECT_EQ(InForceAt("gyro.offset", kEndOfTime), 3);

  const auto as_of = store_->CalibrationAsOf("rig", t0 + 3500);
  ASSERT_TRUE(as_of.ok());
  EXPECT_EQ(as_of->gyro->offset, 2.0);
  EXPECT_EQ(store_->CalibrationAsOf("rig", t0).status().code(), StatusCode::kNotFound);

  const auto history = store_->CalibrationHistory("rig", "gyro.offset");
  ASSERT_TRUE(history.ok());
  ASSERT_EQ(history->size(), 3u);
  EXPECT_EQ((*history)[1].created_at_us, t0 + 2000);
  EXPECT_EQ((*history)[1].accepted_at_us, t0 + 3000);

  // Pins need an accepted version; unpinning needs a pin.
  ASSERT_TRUE(store_->ProposeCalibration(OffsetVersion(4.0)).ok());
  EXPECT_EQ(store_->PinCalibration("rig", "gyro.offset", 4).code(),
            StatusCode::kFailedPrecondition);
  EXPECT_EQ(store_->PinCalibration("rig", "gyro.offset", 9).code(), StatusCode::kNotFound);
  EXPECT_EQ(store_->UnpinCalibration("rig", "gyro.offset").code(), StatusCode::kFailedPrecondition);
}

TEST_F(SqliteStoreTest, CalibrationWithVersionsReplacesTheChosenComponents) {
  const TimeUs t0 = FakeClock::kStart;
  clock_.Set(t0 + 1000);
  CalibrationWriteOptions write;
  write.accept = true;
  ASSERT_TRUE(store_->StoreCalibration(ExampleCalibration("rig"), write).ok());
  clock_.Set(t0 + 2000);
  ASSERT_TRUE(store_->PutCalibration(OffsetVersion(1.0)).ok());      // gyro.offset v2
  ASSERT_TRUE(store_->ProposeCalibration(OffsetVersion(7.0)).ok());  // v3, proposed only

  std::vector<CalibrationVersion> used;
  const auto now = store_->CalibrationWithVersions("rig", kEndOfTime, {}, &used);
  ASSERT_TRUE(now.ok()) << now.status().ToString();
  EXPECT_EQ(now->gyro->offset, 1.0);  // nothing chosen: what is in force
  const auto proposed =
      store_->CalibrationWithVersions("rig", kEndOfTime, {{"gyro.offset", 3}}, &used);
  ASSERT_TRUE(proposed.ok()) << proposed.status().ToString();
  EXPECT_EQ(proposed->gyro->offset, 7.0);  // a proposed version is a deliberate choice
  const auto offset = std::find_if(used.begin(), used.end(), [](const CalibrationVersion& v) {
    return v.component == "gyro.offset";
  });
  ASSERT_NE(offset, used.end());
  EXPECT_EQ(offset->version, 3);
  // Every other component as in force: the chosen one only replaced.
  ASSERT_TRUE(proposed->accelerometers[1].has_value());
  EXPECT_EQ(proposed->accelerometers[1]->bias, now->accelerometers[1]->bias);
  // As of before the second put: v1 of everything.
  const auto before = store_->CalibrationWithVersions("rig", t0 + 1500, {}, &used);
  ASSERT_TRUE(before.ok());
  EXPECT_EQ(before->gyro->offset, ExampleCalibration("rig").gyro->offset);

  EXPECT_EQ(store_->CalibrationWithVersions("rig", kEndOfTime, {{"gyro.offset", 9}}, &used)
                .status()
                .code(),
            StatusCode::kNotFound);
  EXPECT_EQ(store_
                ->CalibrationWithVersions("rig", kEndOfTime,
                                          {{"gyro.offset", 1}, {"gyro.offset", 2}}, &used)
                .status()
                .code(),
            StatusCode::kInvalidArgument);
  EXPECT_EQ(store_->CalibrationWithVersions("nobody", kEndOfTime, {}, &used).status().code(),
            StatusCode::kNotFound);
}

TEST_F(SqliteStoreTest, SessionCheckpointAndResultRoundTrip) {
  ASSERT_TRUE(store_->StoreCalibration(ExampleCalibration("rig"), {true, "", "", ""}).ok());
  SessionRecord s;
  s.id = "s-1";
  s.sensor_set = "rig";
  s.config = {{"engine", "ekf"}, {"checkpoint_every_s", 5}};
  s.calibration_versions = {{"accel.a1.bias", 1}, {"gyro.offset", 1}};
  ASSERT_TRUE(store_->CreateSession(s).ok());
  EXPECT_EQ(store_->CreateSession(s).code(), StatusCode::kAlreadyExists);
  SessionRecord bad = s;
  bad.id = "s-2";
  bad.calibration_versions = {{"gyro.offset", 5}};
  EXPECT_EQ(store_->CreateSession(bad).code(), StatusCode::kInvalidArgument);

  Checkpoint cp{"s-1", 42, std::string("\0\x01\xffpipeline", 11), 0};
  ASSERT_TRUE(store_->WriteCheckpoint(cp).get().ok());
  const auto got_cp = store_->GetCheckpoint("s-1");
  ASSERT_TRUE(got_cp.ok());
  cp.written_at_us = FakeClock::kStart;
  EXPECT_EQ(*got_cp, cp);
  // Older than what is durable: refused; unknown session: not found.
  EXPECT_EQ(store_->WriteCheckpoint({"s-1", 41, "x", 0}).get().code(),
            StatusCode::kFailedPrecondition);
  EXPECT_EQ(store_->WriteCheckpoint({"s-9", 1, "x", 0}).get().code(), StatusCode::kNotFound);

  ASSERT_TRUE(store_->SetSessionState("s-1", SessionState::kClosed).ok());
  EXPECT_EQ(store_->SetSessionState("s-9", SessionState::kClosed).code(), StatusCode::kNotFound);
  const auto got = store_->GetSession("s-1");
  ASSERT_TRUE(got.ok());
  s.state = SessionState::kClosed;
  s.applied_seq = s.durable_seq = 42;
  s.created_at_us = s.updated_at_us = FakeClock::kStart;
  EXPECT_EQ(*got, s);
  const auto closed = store_->ListSessions("rig", SessionState::kClosed);
  ASSERT_TRUE(closed.ok());
  EXPECT_EQ(closed->size(), 1u);
  EXPECT_TRUE(store_->ListSessions("rig", SessionState::kOpen)->empty());

  StoredResult r;
  r.session_id = "s-1";
  r.t_us = FakeClock::kStart + 10;
  r.data_t_s = 41.7;
  r.kind = ResultKind::kFinal;
  r.convergence = ConvergenceState::kConverged;
  r.result.method = "ekf";
  r.result.converged = true;
  r.result.converged_after_s = 41.7;
  r.result.l_in_a1 = Vec2(0.4360, -0.0591);
  r.result.r_in_a1 = Vec2(0.2180, 0.6225);
  r.result.DeriveFromLR();
  r.result.sigma.distance_a1_a2_m = 0.0011;
  r.result.delta_rad = 0.0132;
  r.result.accelerometers = {{"a2", Vec2(0.436, -0.0591), 0.736, 0.0132, false}};
  r.result.extra = {{"nees", 1.9}};
  const auto id = store_->AddResult(r);
  ASSERT_TRUE(id.ok()) << id.status().ToString();
  StoredResult periodic = r;
  periodic.kind = ResultKind::kPeriodic;
  periodic.t_us = FakeClock::kStart + 5;
  ASSERT_TRUE(store_->AddResult(periodic).ok());
  EXPECT_EQ(store_->AddResult(StoredResult{}).status().code(), StatusCode::kNotFound);

  const auto finals = store_->ResultsForSensorSet("rig", 0, kEndOfTime, /*final_only=*/true);
  ASSERT_TRUE(finals.ok()) << finals.status().ToString();
  ASSERT_EQ(finals->size(), 1u);
  r.id = *id;
  r.sensor_set = "rig";
  EXPECT_EQ((*finals)[0], r);
  const auto window = store_->ResultsForSensorSet("rig", FakeClock::kStart, FakeClock::kStart + 9,
                                                  /*final_only=*/false);
  ASSERT_TRUE(window.ok());
  ASSERT_EQ(window->size(), 1u);
  EXPECT_EQ((*window)[0].kind, ResultKind::kPeriodic);
  EXPECT_EQ(store_->ResultsForSession("s-1")->size(), 2u);

  // Several at once: all or none. The bad one (unknown session) is named by its index and
  // takes the good rows before it back with it.
  std::vector<StoredResult> many(3, periodic);
  many[0].data_t_s = 1.0;
  many[1].data_t_s = 2.0;
  many[2].session_id = "s-9";
  const Status refused = store_->AddResults(many);
  EXPECT_EQ(refused.code(), StatusCode::kNotFound);
  EXPECT_NE(refused.message().find("results[2]"), std::string::npos) << refused.message();
  EXPECT_EQ(store_->ResultsForSession("s-1")->size(), 2u);
  many.pop_back();
  ASSERT_TRUE(store_->AddResults(many).ok());
  const auto all = store_->ResultsForSession("s-1");
  ASSERT_TRUE(all.ok());
  ASSERT_EQ(all->size(), 4u);
  EXPECT_TRUE(store_->AddResults({}).ok());
}

// A live session's end: the finals and the closed state in one queued transaction.
TEST_F(SqliteStoreTest, CloseSessionAsyncStoresTheFinalsAndTheStateTogether) {
  ASSERT_TRUE(store_->StoreCalibration(ExampleCalibration("rig"), {true, "", "", ""}).ok());
  SessionRecord s;
  s.id = "s-1";
  s.sensor_set = "rig";
  ASSERT_TRUE(store_->CreateSession(s).ok());
  StoredResult final_rls;
  final_rls.session_id = "s-1";
  final_rls.kind = ResultKind::kFinal;
  final_rls.result.method = "rls";
  final_rls.result.l_in_a1 = Vec2(0.4360, -0.0591);
  final_rls.result.r_in_a1 = Vec2(0.2180, 0.6225);
  final_rls.result.DeriveFromLR();
  StoredResult final_ekf = final_rls;
  final_ekf.result.method = "ekf-aug";
  auto Close = [&](const std::string& id, std::vector<StoredResult> finals) {
    std::promise<Status> done;
    auto f = done.get_future();
    store_->CloseSessionAsync(id, std::move(finals),
                              [&done](const Status& st) { done.set_value(st); });
    return f.get();
  };
  // Unknown session: NOT_FOUND and nothing stored (the finals name s-1, the call s-9).
  EXPECT_EQ(Close("s-9", {final_rls}).code(), StatusCode::kNotFound);
  EXPECT_TRUE(store_->ResultsForSession("s-1")->empty());
  EXPECT_EQ(store_->GetSession("s-1")->state, SessionState::kOpen);
  // A bad final (unknown session in a row) takes the state change back with it.
  StoredResult stray = final_rls;
  stray.session_id = "s-9";
  EXPECT_EQ(Close("s-1", {final_rls, stray}).code(), StatusCode::kNotFound);
  EXPECT_TRUE(store_->ResultsForSession("s-1")->empty());
  EXPECT_EQ(store_->GetSession("s-1")->state, SessionState::kOpen);

  ASSERT_TRUE(Close("s-1", {final_rls, final_ekf}).ok());
  EXPECT_EQ(store_->GetSession("s-1")->state, SessionState::kClosed);
  const auto stored = store_->ResultsForSession("s-1");
  ASSERT_TRUE(stored.ok());
  ASSERT_EQ(stored->size(), 2u);
  EXPECT_EQ((*stored)[0].result.method, "rls");
  EXPECT_EQ((*stored)[1].result.method, "ekf-aug");
}

// An upload: the session, its results and its closed state in one transaction, all or nothing.
TEST_F(SqliteStoreTest, StoreClosedSessionStoresEverythingOrNothing) {
  const auto versions = store_->StoreCalibration(ExampleCalibration("rig"), {true, "", "", ""});
  ASSERT_TRUE(versions.ok());
  SessionRecord s;
  s.id = "up-1";
  s.sensor_set = "rig";
  s.config = {{"upload", true}};
  s.calibration_versions = {{(*versions)[0].component, (*versions)[0].version}};
  StoredResult periodic;
  periodic.session_id = "up-1";
  periodic.kind = ResultKind::kPeriodic;
  periodic.data_t_s = 1.0;
  periodic.result.method = "rls";
  periodic.result.l_in_a1 = Vec2(0.4360, -0.0591);
  periodic.result.r_in_a1 = Vec2(0.2180, 0.6225);
  periodic.result.DeriveFromLR();
  StoredResult final_rls = periodic;
  final_rls.kind = ResultKind::kFinal;
  final_rls.data_t_s = 30.0;

  // A result of another session: INVALID_ARGUMENT naming it, and no session left behind.
  StoredResult stray = final_rls;
  stray.session_id = "up-9";
  const Status refused = store_->StoreClosedSession(s, {periodic, stray});
  EXPECT_EQ(refused.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(refused.message().find("results[1]"), std::string::npos) << refused.message();
  EXPECT_EQ(store_->GetSession("up-1").status().code(), StatusCode::kNotFound);
  // A calibration version that does not exist fails inside the transaction: nothing stored.
  SessionRecord bad = s;
  bad.calibration_versions.push_back({"gyro.offset", 99});
  EXPECT_EQ(store_->StoreClosedSession(bad, {periodic, final_rls}).code(),
            StatusCode::kInvalidArgument);
  EXPECT_EQ(store_->GetSession("up-1").status().code(), StatusCode::kNotFound);
  EXPECT_TRUE(store_->ResultsForSession("up-1")->empty());

  ASSERT_TRUE(store_->StoreClosedSession(s, {periodic, final_rls}).ok());
  const auto stored_session = store_->GetSession("up-1");
  ASSERT_TRUE(stored_session.ok());
  EXPECT_EQ(stored_session->state, SessionState::kClosed);
  EXPECT_EQ(stored_session->config, s.config);
  EXPECT_EQ(stored_session->calibration_versions, s.calibration_versions);
  const auto stored = store_->ResultsForSession("up-1");
  ASSERT_TRUE(stored.ok());
  ASSERT_EQ(stored->size(), 2u);
  EXPECT_EQ((*stored)[0].kind, ResultKind::kPeriodic);
  EXPECT_EQ((*stored)[1].kind, ResultKind::kFinal);
  // The same id again: ALREADY_EXISTS, the first one untouched.
  EXPECT_EQ(store_->StoreClosedSession(s, {final_rls}).code(), StatusCode::kAlreadyExists);
  EXPECT_EQ(store_->ResultsForSession("up-1")->size(), 2u);
}

TEST_F(SqliteStoreTest, QueuedCheckpointsOfOneSessionCoalesceAndAllComplete) {
  ASSERT_TRUE(store_->CreateSession({"s", "rig", {}, SessionState::kOpen, {}, 0, 0, 0, 0}).ok());
  ASSERT_TRUE(store_->CreateSession({"t", "rig", {}, SessionState::kOpen, {}, 0, 0, 0, 0}).ok());
  constexpr int kWrites = 200;
  std::vector<std::future<Status>> done;
  for (int seq = 1; seq <= kWrites; ++seq) {
    done.push_back(store_->WriteCheckpoint({"s", seq, std::string(1024, 'a'), 0}));
    done.push_back(store_->WriteCheckpoint({"t", seq, std::string(1024, 'b'), 0}));
    // A failing job in the same group must not take the others down.
    done.push_back(store_->WriteCheckpoint({"missing", seq, "x", 0}));
  }
  for (std::size_t i = 0; i < done.size(); ++i) {
    const Status s = done[i].get();
    EXPECT_EQ(s.code(), i % 3 == 2 ? StatusCode::kNotFound : StatusCode::kOk) << i;
  }
  EXPECT_EQ(store_->GetCheckpoint("s")->seq, kWrites);
  EXPECT_EQ(store_->GetSession("t")->durable_seq, kWrites);
}

TEST_F(SqliteStoreTest, BackupIsAConsistentOpenableCopy) {
  ASSERT_TRUE(store_->StoreCalibration(ExampleCalibration("rig"), {true, "", "", ""}).ok());
  const std::string copy = dir_.File("backup.db");
  ASSERT_TRUE(store_->Backup(copy).ok());
  EXPECT_EQ(store_->Backup(copy).code(), StatusCode::kAlreadyExists);
  const auto reopened = SqliteStore::Open(copy, options_);
  ASSERT_TRUE(reopened.ok()) << reopened.status().ToString();
  const auto current = (*reopened)->CurrentCalibration("rig");
  ASSERT_TRUE(current.ok());
  EXPECT_EQ(*current, ExampleCalibration("rig"));
}

// Builds a file at schema version `version` with data that version can hold, then opens it.
TEST(SqliteStoreMigration, UpgradesFromEveryOlderVersion) {
  for (int version = 0; version < sqlite::kSchemaVersion; ++version) {
    SCOPED_TRACE("from schema version " + std::to_string(version));
    TempDir dir;
    const std::string path = dir.File("old.db");
    {
      auto c = sqlite::Connection::Open(path, false, 1000);
      ASSERT_TRUE(c.ok());
      ASSERT_TRUE(sqlite::Migrate(**c, version).ok());
      EXPECT_EQ(*(*c)->QueryInt("PRAGMA user_version"), version);
      if (version >= 1) {
        ASSERT_TRUE(
            (*c)->ExecScript("INSERT INTO sensor_sets VALUES ('old', 'd', 'volts', 9.81, 1, 1);"
                             "INSERT INTO calibrations (sensor_set, component, version, status, "
                             "value_json, has_provenance, method, recording_sha256, "
                             "recording_file, samples, provenance_created_at, produced_by, "
                             "session_id, created_by, created_us, accepted_us, accepted_by) "
                             "VALUES ('old', 'gyro.offset', 1, 'accepted', '{\"offset\": 2.5}', "
                             "0, '', '', '', 0, '', '', '', '', 5, 5, '')")
                .ok());
      }
    }
    auto store = SqliteStore::Open(path, {});
    ASSERT_TRUE(store.ok()) << store.status().ToString();
    if (version >= 1) {
      const auto cal = (*store)->CurrentCalibration("old");
      ASSERT_TRUE(cal.ok()) << cal.status().ToString();
      EXPECT_EQ(cal->gyro->offset, 2.5);
    }
    // Every table of the latest version works.
    ASSERT_TRUE((*store)->CreateSensorSet(ExampleSensorSet("new")).ok());
    ASSERT_TRUE(
        (*store)->CreateSession({"s", "new", {}, SessionState::kOpen, {}, 0, 0, 0, 0}).ok());
    ASSERT_TRUE((*store)->WriteCheckpoint({"s", 1, "state", 0}).get().ok());
    StoredResult r;
    r.session_id = "s";
    ASSERT_TRUE((*store)->AddResult(r).ok());
    store->reset();
    auto c = sqlite::Connection::Open(path, true, 1000);
    ASSERT_TRUE(c.ok());
    EXPECT_EQ(*(*c)->QueryInt("PRAGMA user_version"), sqlite::kSchemaVersion);
  }
}

}  // namespace
}  // namespace accelpos::storage
