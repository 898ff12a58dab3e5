#pragma once
// `accelpos report --session ID`: the networked half lives in net_report.cc (service builds
// only, it needs the generated gRPC client) and plugs itself in here at start-up, so that
// cmd_report.cc builds without the service.
#include <string>

#include "client/server_flags.h"
#include "core/report/html_report.h"

namespace accelpos::cli {

struct SessionReportArgs {
  std::string session_id;
  ServerFlags server;
};

// Fills *doc with what the server stores for the session; returns an exit code (0 ok, 3
// unreachable, 4 refused) after printing one line on failure.
using SessionReportFetcher = int (*)(const SessionReportArgs& args, report::ReportDocument* doc);

// Null in a build without the service.
SessionReportFetcher& SessionFetcher();

}  // namespace accelpos::cli
