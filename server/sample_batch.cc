#include "server/sample_batch.h"

#include <fmt/format.h>

namespace accelpos::server {

Status SamplesFromBatch(const v1::SampleBatch& b, std::size_t max_samples,
                        std::vector<Sample>* out) {
  const size_t n = static_cast<size_t>(b.t_s_size());
  if (n == 0) return InvalidArgument("batch: t_s is empty");
  if (n > max_samples) {
    return ResourceExhausted(
        fmt::format("batch: {} samples exceed the limit of {}", n, max_samples));
  }
  auto check = [&](int size, const char* name, bool optional) -> Status {
    if (optional && size == 0) return Status::Ok();
    if (static_cast<size_t>(size) != n) {
      return InvalidArgument(
          fmt::format("batch: column {} has {} values, t_s has {}", name, size, n));
    }
    return Status::Ok();
  };
  ACCELPOS_RETURN_IF_ERROR(check(b.gyro_size(), "gyro", false));
  ACCELPOS_RETURN_IF_ERROR(check(b.a1x_size(), "a1x", false));
  ACCELPOS_RETURN_IF_ERROR(check(b.a1y_size(), "a1y", false));
  ACCELPOS_RETURN_IF_ERROR(check(b.a2x_size(), "a2x", false));
  ACCELPOS_RETURN_IF_ERROR(check(b.a2y_size(), "a2y", false));
  ACCELPOS_RETURN_IF_ERROR(check(b.encoder_rad_size(), "encoder_rad", true));
  out->resize(n);
  for (size_t i = 0; i < n; ++i) {
    Sample& s = (*out)[i];
    const int k = static_cast<int>(i);
    s.t_s = b.t_s(k);
    s.gyro = b.gyro(k);
    s.accel[0] = Vec2(b.a1x(k), b.a1y(k));
    s.accel[1] = Vec2(b.a2x(k), b.a2y(k));
    if (b.encoder_rad_size() > 0) s.encoder_rad = b.encoder_rad(k);
  }
  return Status::Ok();
}

void AppendSample(const Sample& s, v1::SampleBatch* b) {
  b->add_t_s(s.t_s);
  b->add_gyro(s.gyro);
  b->add_a1x(s.accel[0].x());
  b->add_a1y(s.accel[0].y());
  b->add_a2x(s.accel[1].x());
  b->add_a2y(s.accel[1].y());
}

}  // namespace accelpos::server
