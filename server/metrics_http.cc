#include "server/metrics_http.h"

#include <atomic>
#include <charconv>
#include <chrono>

#include <sys/socket.h>

#include <fmt/format.h>

// Last: it pulls in <resolv.h>, whose `_res` macro breaks Eigen headers included after it.
#include <httplib.h>

namespace accelpos::server {

Result<std::unique_ptr<MetricsHttpServer>> MetricsHttpServer::Start(const std::string& host_port,
                                                                    const Metrics* metrics) {
  const auto colon = host_port.rfind(':');
  if (colon == std::string::npos || colon == 0 || colon + 1 == host_port.size()) {
    return InvalidArgument("--metrics must be HOST:PORT (got '" + host_port + "')");
  }
  std::string host = host_port.substr(0, colon);
  if (host.size() > 2 && host.front() == '[' && host.back() == ']') {
    host = host.substr(1, host.size() - 2);
  }
  int port = -1;
  const char* first = host_port.data() + colon + 1;
  const char* last = host_port.data() + host_port.size();
  const auto [end, ec] = std::from_chars(first, last, port);
  if (ec != std::errc() || end != last || port < 0 || port > 65535) {
    return InvalidArgument("--metrics: bad port in '" + host_port + "'");
  }
  std::unique_ptr<MetricsHttpServer> self(new MetricsHttpServer());
  self->http_ = std::make_unique<httplib::Server>();
  // httplib's default adds SO_REUSEPORT, with which a second server would silently share a
  // busy port; SO_REUSEADDR alone still allows a quick restart.
  self->http_->set_socket_options([](int sock) {
    int yes = 1;
    ::setsockopt(sock, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof(yes));
  });
  self->http_->Get("/metrics", [metrics](const httplib::Request&, httplib::Response& res) {
    res.set_content(metrics->Render(), "text/plain; version=0.0.4; charset=utf-8");
  });
  if (port == 0) {
    port = self->http_->bind_to_any_port(host);
    if (port <= 0) return Unavailable("--metrics: could not bind " + host_port);
  } else if (!self->http_->bind_to_port(host, port)) {
    return Unavailable("--metrics: could not bind " + host_port + " (address in use?)");
  }
  self->address_ = fmt::format("{}:{}", host_port.substr(0, colon), port);
  httplib::Server* http = self->http_.get();
  auto exited = std::make_shared<std::atomic<bool>>(false);
  self->thread_ = std::thread([http, exited] {
    http->listen_after_bind();
    *exited = true;
  });
  // httplib's stop() is a no-op until the loop runs: wait for it so Stop() cannot miss it.
  while (!http->is_running() && !*exited) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  return self;
}

void MetricsHttpServer::Stop() {
  if (!http_) return;
  http_->stop();
  if (thread_.joinable()) thread_.join();
  http_.reset();
}

MetricsHttpServer::~MetricsHttpServer() { Stop(); }

}  // namespace accelpos::server
