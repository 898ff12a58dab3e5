#include "core/noise/noise_json.h"

namespace accelpos::noise {

nlohmann::json AllanToJson(const AllanResult& allan) {
  nlohmann::json out = nlohmann::json::array();
  for (const AllanPoint& p : allan.points) {
    out.push_back({{"tau_s", p.tau_s},
                   {"adev", p.adev},
                   {"error", 0.5 * (p.adev_hi - p.adev_lo)},
                   {"adev_lo", p.adev_lo},
                   {"adev_hi", p.adev_hi},
                   {"edf", p.edf},
                   {"m", p.m}});
  }
  return out;
}

nlohmann::json IeeeCoefficientsToJson(const IeeeFit& fit) {
  nlohmann::json out = nlohmann::json::object();
  const std::pair<const char*, const CoefficientEstimate*> terms[] = {
      {"quantization_q_rad", &fit.q},
      {"angle_random_walk_n_rad_per_sqrt_s", &fit.n},
      {"bias_instability_b_rad_s", &fit.b},
      {"rate_random_walk_k_rad_per_s_sqrt_s", &fit.k},
      {"rate_ramp_r_rad_s2", &fit.r}};
  for (const auto& [key, est] : terms) {
    if (!est->present) continue;
    const std::string k = key;
    out[k] = est->value;
    out[k + "_lo"] = est->lo;
    out[k + "_hi"] = est->hi;
  }
  if (fit.white_noise_corner_hz > 0.0) {
    out["white_noise_corner_hz"] = fit.white_noise_corner_hz;
    out["white_noise_corner_hz_lo"] = fit.white_noise_corner_lo_hz;
    out["white_noise_corner_hz_hi"] = fit.white_noise_corner_hi_hz;
  }
  if (!fit.sinusoids.empty()) {
    nlohmann::json sins = nlohmann::json::array();
    for (const SinusoidTerm& st : fit.sinusoids) {
      sins.push_back({{"hz", st.frequency_hz}, {"amplitude_rad_s", st.amplitude_rad_s}});
    }
    out["sinusoids"] = sins;
  }
  out["method"] = fit.summary.method;
  return out;
}

nlohmann::json ArmaFitToJson(const ArmaFit& fit) {
  return {{"p", fit.model.p},   {"q", fit.model.q},           {"ar", fit.model.ar},
          {"ma", fit.model.ma}, {"sigma2", fit.model.sigma2}, {"aic", fit.aic},
          {"bic", fit.bic},     {"hqic", fit.hqic},           {"loglik", fit.loglik},
          {"mean", fit.mean},   {"seed_aic", fit.seed_aic}};
}

nlohmann::json RunsTestToJson(const RunsTestResult& r) {
  return {{"n", r.n},
          {"n_plus", r.n_plus},
          {"n_minus", r.n_minus},
          {"runs", r.runs},
          {"mu_r", r.mu_r},
          {"sigma_r", r.sigma_r},
          {"kappa", r.kappa},
          {"p_value", r.p_value},
          {"lower_bound", r.lower_bound},
          {"upper_bound", r.upper_bound},
          {"accepted", r.accepted}};
}

nlohmann::json JarqueBeraToJson(const JarqueBeraResult& jb) {
  return {{"jarque_bera", jb.statistic},
          {"p_value", jb.p_value},
          {"skewness", jb.skewness},
          {"kurtosis", jb.kurtosis}};
}

}  // namespace accelpos::noise
