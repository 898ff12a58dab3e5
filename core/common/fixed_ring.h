#pragma once
// The last `capacity` values pushed, oldest overwritten first: a window over a stream in
// storage allocated once (no allocation per sample). Indexing is by age, never by storage
// slot, so whatever reads it in order (a sum, a scan) gives the same result after a
// checkpoint has rebuilt it oldest-first (Save/Load below) as without one.
// Not for rings read in storage order (the streaming Savitzky–Golay filter's dot products from
// its write slot, the analytic engine's prefilter, pairing window and reservoir): those save
// their raw slots with the write index, and moving them here would break their restores.
#include <algorithm>
#include <cstdint>
#include <string>
#include <vector>

#include "core/common/archive.h"
#include "core/common/status.h"

namespace accelpos {

template <typename T>
class FixedRing {
 public:
  FixedRing() = default;
  // lazy: the storage is allocated at the first Push() (rings that some engines never use).
  explicit FixedRing(int capacity, bool lazy = false) : capacity_(std::max(1, capacity)) {
    if (!lazy) slots_.resize(static_cast<size_t>(capacity_));
  }

  int capacity() const { return capacity_; }
  int size() const { return count_; }
  bool empty() const { return count_ == 0; }
  bool full() const { return count_ == capacity_; }
  void clear() { count_ = write_ = 0; }  // keeps the storage

  // i-th oldest (0: the oldest) and i-th newest (0: the newest); 0 ≤ i < size().
  const T& oldest(int i = 0) const { return slots_[Slot(write_ - count_ + i)]; }
  T& newest(int i = 0) { return slots_[Slot(write_ - 1 - i)]; }
  const T& newest(int i = 0) const { return slots_[Slot(write_ - 1 - i)]; }

  // Appends v; when full, the oldest is dropped (read it with oldest() before, if needed).
  T& Push(const T& v) {
    if (slots_.empty()) slots_.resize(static_cast<size_t>(capacity_));
    T& slot = slots_[static_cast<size_t>(write_)];
    slot = v;
    write_ = (write_ + 1) % capacity_;
    count_ = std::min(count_ + 1, capacity_);
    return slot;
  }

  // The count, then the values oldest first, each by save(w, value): the newest `keep` of them
  // (all by default; fewer when the older ones can no longer be read).
  template <typename SaveValue>
  void Save(ArchiveWriter* w, SaveValue save, int keep = -1) const {
    if (keep < 0 || keep > count_) keep = count_;
    w->I64(keep);
    for (int i = count_ - keep; i < count_; ++i) save(w, oldest(i));
  }
  // The inverse of Save: load(r, &value) returns a Status; `what` names the ring in errors.
  template <typename LoadValue>
  Status Load(ArchiveReader* r, const char* what, LoadValue load) {
    std::int64_t n = 0;
    ACCELPOS_RETURN_IF_ERROR(r->I64(&n, what));
    if (n < 0 || n > capacity_) {
      return DataLoss(std::string("checkpoint: ") + what + " too long");
    }
    clear();
    if (n > 0 && slots_.empty()) slots_.resize(static_cast<size_t>(capacity_));
    for (int i = 0; i < n; ++i) {
      ACCELPOS_RETURN_IF_ERROR(load(r, &slots_[static_cast<size_t>(i)]));
    }
    count_ = static_cast<int>(n);
    write_ = count_ % capacity_;
    return Status::Ok();
  }

 private:
  size_t Slot(int i) const {
    return static_cast<size_t>(((i % capacity_) + capacity_) % capacity_);
  }

  std::vector<T> slots_;
  int capacity_ = 1;
  int write_ = 0, count_ = 0;
};

}  // namespace accelpos
