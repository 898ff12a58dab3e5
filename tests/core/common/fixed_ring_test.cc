// FixedRing (core/common/fixed_ring.h): age order through wrap-around, and a Save/Load that
// rebuilds the same ages (the storage rotation is not part of the state).
#include "core/common/fixed_ring.h"

#include <gtest/gtest.h>

#include <string>

namespace accelpos {
namespace {

void SaveF64(ArchiveWriter* w, double v) { w->F64(v); }
Status LoadF64(ArchiveReader* r, double* v) { return r->F64(v, "value"); }

TEST(FixedRing, KeepsTheLastCapacityValuesInAgeOrder) {
  FixedRing<double> ring(3);
  EXPECT_TRUE(ring.empty());
  for (int v = 1; v <= 5; ++v) {
    if (ring.full()) {
      EXPECT_EQ(ring.oldest(), v - 3);  // the value the push drops
    }
    ring.Push(v);
  }
  ASSERT_EQ(ring.size(), 3);
  EXPECT_TRUE(ring.full());
  EXPECT_EQ(ring.oldest(0), 3);
  EXPECT_EQ(ring.oldest(2), 5);
  EXPECT_EQ(ring.newest(0), 5);
  EXPECT_EQ(ring.newest(2), 3);
  ring.newest() = 50;  // in place, as a bucket merges into its newest entry
  EXPECT_EQ(ring.oldest(2), 50);
  ring.clear();
  EXPECT_TRUE(ring.empty());
  ring.Push(7);
  EXPECT_EQ(ring.oldest(), 7);
  EXPECT_EQ(ring.newest(), 7);
}

TEST(FixedRing, SaveAndLoadRebuildTheSameAgesAndContinueAlike) {
  FixedRing<double> a(4);
  for (int v = 1; v <= 6; ++v) a.Push(v);  // wrapped: storage rotated by 2
  ArchiveWriter w;
  a.Save(&w, SaveF64);
  FixedRing<double> b(4, /*lazy=*/true);
  ArchiveReader r(w.bytes());
  ASSERT_TRUE(b.Load(&r, "ring", LoadF64).ok());
  a.Push(7);
  b.Push(7);
  ASSERT_EQ(b.size(), a.size());
  for (int i = 0; i < a.size(); ++i) EXPECT_EQ(b.oldest(i), a.oldest(i)) << i;
}

TEST(FixedRing, SavesOnlyTheNewestKeepValues) {
  FixedRing<double> a(5);
  for (int v = 1; v <= 4; ++v) a.Push(v);
  ArchiveWriter w;
  a.Save(&w, SaveF64, 2);
  FixedRing<double> b(5);
  ArchiveReader r(w.bytes());
  ASSERT_TRUE(b.Load(&r, "ring", LoadF64).ok());
  ASSERT_EQ(b.size(), 2);
  EXPECT_EQ(b.oldest(0), 3);
  EXPECT_EQ(b.oldest(1), 4);
}

TEST(FixedRing, LoadRefusesMoreValuesThanItsCapacityNamingTheRing) {
  FixedRing<double> a(5);
  for (int v = 1; v <= 5; ++v) a.Push(v);
  ArchiveWriter w;
  a.Save(&w, SaveF64);
  FixedRing<double> small(4);
  ArchiveReader r(w.bytes());
  const Status s = small.Load(&r, "convergence history", LoadF64);
  EXPECT_FALSE(s.ok());
  EXPECT_NE(s.message().find("convergence history too long"), std::string::npos) << s.message();
  // A truncated archive: the value's own read fails, nothing is claimed loaded.
  ArchiveWriter t;
  t.I64(2);
  t.F64(1.0);
  FixedRing<double> c(4);
  ArchiveReader rt(t.bytes());
  EXPECT_FALSE(c.Load(&rt, "ring", LoadF64).ok());
  EXPECT_TRUE(c.empty());
}

}  // namespace
}  // namespace accelpos
