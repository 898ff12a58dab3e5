#pragma once
// Throw-away TLS material for the TLS tests, generated at test time by the committed script
// tests/data/tls/make_test_certs.sh with the openssl CLI (nothing secret is committed).
// Header-only so that both the server and the client test binaries use it.
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <unistd.h>

namespace accelpos::tls_testing {

struct TestCertificates {
  std::string dir;  // empty: generation failed (see `error`)
  std::string error;
  std::string Path(const std::string& name) const { return dir + "/" + name; }
  std::string Read(const std::string& name) const {
    std::ifstream in(Path(name), std::ios::binary);
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
  }
};

// Generated once per process into a fresh folder under the temp directory.
inline const TestCertificates& Certificates() {
  static const TestCertificates certs = [] {
    TestCertificates c;
    const char* tmp = std::getenv("TMPDIR");
    const std::string dir =
        std::string(tmp && *tmp ? tmp : "/tmp") + "/accelpos-tls-" + std::to_string(::getpid());
    std::filesystem::remove_all(dir);
    const std::string cmd = std::string("bash '") + ACCELPOS_SOURCE_DIR +
                            "/tests/data/tls/make_test_certs.sh' '" + dir + "' 2>&1";
    if (std::system(cmd.c_str()) != 0) {
      c.error = "make_test_certs.sh failed (is the openssl CLI installed?): " + cmd;
      return c;
    }
    c.dir = dir;
    return c;
  }();
  return certs;
}

}  // namespace accelpos::tls_testing
