#pragma once
// Normality checks of the HF gyro noise (positioning-math.md §8): Jarque–Bera and the data
// of a normal probability plot.

#include <span>
#include <vector>

#include "core/common/status.h"

namespace accelpos::noise {

// Matches statsmodels.stats.stattools.jarque_bera: biased (moment) skewness and kurtosis
// (not excess), JB = n/6 (S² + (K − 3)²/4), p = χ²₂ survival = exp(−JB/2).
struct JarqueBeraResult {
  double statistic = 0.0;
  double p_value = 1.0;
  double skewness = 0.0;
  double kurtosis = 0.0;  // 3 for a normal distribution
};
Result<JarqueBeraResult> JarqueBera(std::span<const double> x);

enum class PlottingPositions {
  kBlom,      // (i − 0.375)/(n + 0.25), i = 1..n
  kFilliben,  // Filliben (1975): 1 − 0.5^(1/n) at the ends, (i − 0.3175)/(n + 0.365) inside
};
struct NormalProbabilityPlot {
  std::vector<double> sorted;       // data, ascending
  std::vector<double> theoretical;  // standard normal quantiles of the plotting positions
  double slope = 0.0;               // least-squares line sorted ≈ intercept + slope·theoretical
  double intercept = 0.0;           // (≈ σ and mean for normal data)
  double correlation = 0.0;         // probability-plot correlation coefficient
};
Result<NormalProbabilityPlot> NormalProbabilityPlotData(
    std::span<const double> x, PlottingPositions positions = PlottingPositions::kBlom);

}  // namespace accelpos::noise
