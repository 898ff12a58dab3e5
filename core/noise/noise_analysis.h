#pragma once
// The noise-analysis sequence shared by `accelpos analyze` and `calib compute noise-model`
// (positioning-math.md §8, the seed's Chapter 5), on one static stretch of a rate signal:
//   1. the mean removed (every later step sees the centred series);
//   2. Welch PSD with ~8 s segments (a power of two, 256 … 16384 samples, at least 8
//      segments: ≤ 0.125 Hz resolution resolves the seed's ≈ 2.5 Hz error) and its periodic
//      components (the notch frequency of the complementary filter);
//   3. the overlapping Allan deviation and the IEEE coefficients by the joint NNLS fit, which
//      models the white noise's band limit and — when `model_periodic_in_allan` — the
//      periodic components found in step 2 (allan_coefficients.h says why);
//   4. optionally the runs (stationarity) and Jarque–Bera tests;
//   5. optionally ARMA order selection by AIC over the seed's candidates on the first
//      `max_arma_samples` samples (the exact likelihood costs O(N) per evaluation).
// Steps 2, 3 (the NNLS part), 4 and 5 keep their own Status: a caller that can report a
// partial analysis (analyze) does; one that needs every part (calibration) refuses it.

#include <cstddef>
#include <optional>
#include <span>
#include <string>

#include "core/common/status.h"
#include "core/noise/allan.h"
#include "core/noise/allan_coefficients.h"
#include "core/noise/arma_fit.h"
#include "core/noise/normality.h"
#include "core/noise/runs.h"
#include "core/signal/psd.h"

namespace accelpos::noise {

struct NoiseAnalysisOptions {
  double sample_rate_hz = 0.0;
  AllanOptions allan;  // tau0_s is set from sample_rate_hz
  IeeeNnlsOptions ieee;
  bool model_periodic_in_allan = true;  // the Welch components become NNLS sinusoid terms
  signal::PeakFinderOptions peaks;
  bool stationarity_tests = true;  // runs test and Jarque–Bera
  bool arma = true;
  std::size_t max_arma_samples = 360000;
  ArmaFitOptions arma_fit;
  StationarityOptions runs;
  Status Validate() const;
};

struct NoiseAnalysisSummary {
  bool complete = false;  // every requested step succeeded
  std::string message;
};

struct NoiseAnalysisResult {
  std::size_t samples = 0;
  double mean = 0.0;  // removed before every step (rate unit)
  int welch_nperseg = 0;
  Status periodic_status;  // Welch or the peak finder
  signal::PeakFinderResult periodic;
  AllanResult allan;
  Status ieee_status;
  IeeeFit ieee;
  Status runs_status, normality_status;  // kFailedPrecondition "not requested" when off
  StationarityResult runs;
  JarqueBeraResult normality;
  Status arma_status;
  ArmaSelection arma;  // non-empty fits when arma_status is ok
  std::size_t arma_samples = 0;
  NoiseAnalysisSummary summary;
};

// The Welch segment length the sequence uses for n samples.
int NoiseAnalysisWelchSegment(std::size_t n);

// Fails only on invalid options or input the Allan deviation refuses (NaN/inf with its
// index, fewer than 3 samples).
Result<NoiseAnalysisResult> AnalyzeNoise(std::span<const double> rate,
                                         const NoiseAnalysisOptions& options);

}  // namespace accelpos::noise
