#pragma once
// The content of `accelpos report RECORDING`: every plot is computed by the same core code as
// the CLI's other commands, so the report shows what `analyze`, `filter` and `solve` compute:
// - gyro noise over the LONGEST static hold (calibration/holds.h): the overlapping Allan
//   deviation with χ² error bars and the IEEE slope lines / NNLS model
//   (noise/allan_coefficients.h), and the Welch PSD with its periodic components
//   (signal/psd.h);
// - the raw gyro against the complementary-filtered one (filter/complementary_filter.h),
//   with fresh offsets from the holds and the calibration's noise model (else an ARMA(2,1)
//   fitted on the first hold, as `accelpos filter` does);
// - the convergence of rx, ry, lx, ly and the three distances with ±1σ bands per streaming
//   engine, from the session pipeline (session/session_pipeline.h, as a live session);
// - the analytic engine's kernel density of each parameter with its mode (the estimate);
// - |a| − g of every accelerometer over time (static and motion), and per hold;
// - a sketch of the link with the joint and the sensors at the product's estimate
//   (session/solve_methods.h, the `solve` default).
// What cannot be drawn (no gyro, no static hold, too few samples) becomes a note in the
// report instead of a silently missing plot.

#include <array>
#include <string>
#include <vector>

#include "core/common/calibration.h"
#include "core/common/positioning_result.h"
#include "core/common/recording.h"
#include "core/common/status.h"
#include "core/positioning/engine_runner.h"
#include "core/report/html_report.h"

namespace accelpos::report {

struct RecordingReportOptions {
  std::vector<positioning::EngineKind> engines = {positioning::EngineKind::kRls,
                                                  positioning::EngineKind::kEkfAugmented};
  int estimate_every_samples = 500;
  double filter_window_s = 4.0;      // raw vs filtered gyro: this much data after the 1st hold
  int max_points_per_series = 3000;  // longer time series are decimated (every k-th sample)
  std::string source_name;           // shown in the header (the recording's file name)
  std::string calibration_name;      // idem (empty: SI identity / none)
  Status Validate() const;
};

// Quantities of a convergence track, in order: rx, ry, lx, ly, |A1A2|, |OA1|, |OA2| (m).
inline constexpr int kTrackQuantities = 7;
const char* TrackQuantityName(int q);

struct ConvergenceTrack {
  std::string engine;
  std::vector<double> t_s;
  // value[q][i] and its standard deviation (NaN when the source gives none), m.
  std::array<std::vector<double>, kTrackQuantities> value, sigma;
};

// One plot per quantity, each with a line and (where σ is known) a ±1σ band per track.
std::vector<ReportItem> ConvergenceItems(const std::vector<ConvergenceTrack>& tracks,
                                         const std::string& caption_suffix);
// The link in a1's frame: joint, A1 at the origin, A2 at l (when has_a2).
ReportItem LinkSketchItem(const PositioningResult& result, const std::string& caption);
// Header row + one row per result: method, converged, the distances ± σ, delta.
std::vector<std::vector<std::string>> ResultsTable(const std::vector<PositioningResult>& results);

Result<ReportDocument> BuildRecordingReport(const Recording& recording,
                                            const Calibration& calibration,
                                            const RecordingReportOptions& options);

}  // namespace accelpos::report
