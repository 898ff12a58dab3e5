// `accelpos admin token create|list|revoke`, `accelpos admin backup` and the TLS flags, as
// subprocesses against the real `accelpos-server` binary (a subprocess on an ephemeral
// loopback port with a real SQLite file): the bootstrap of the first token, the token being
// required from then on (exit 4), revocation, the backup file, and TLS / mutual TLS with
// certificates generated at test time (tests/data/tls/make_test_certs.sh).
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <string>

#include <sys/wait.h>
#include <unistd.h>
#include <nlohmann/json.hpp>

#include "tests/client/cli_testing.h"
#include "tests/server/tls_testing.h"

namespace {

namespace fs = std::filesystem;
using accelpos::cli_testing::CliRun;
using accelpos::cli_testing::LastLine;
using accelpos::cli_testing::RunCli;

class CliAdmin : public accelpos::cli_testing::CliServerTest {
 protected:
  CliAdmin() : CliServerTest("accelpos_cli_admin") {}
  CliRun Admin(const std::string& args, const std::string& token = "") {
    return RunCli("admin " + args + " --server " + server_.address() +
                  (token.empty() ? "" : " --token " + token));
  }
  // `accelpos ARGS` with environment assignments ("NAME=value ...") in front.
  static CliRun RunCliWithEnv(const std::string& env, const std::string& args) {
    CliRun run;
    FILE* pipe =
        popen((env + " " + accelpos::cli_testing::CliPath() + " " + args + " 2>&1").c_str(), "r");
    if (!pipe) return run;
    char buf[4096];
    size_t n = 0;
    while ((n = fread(buf, 1, sizeof buf, pipe)) > 0) run.out.append(buf, n);
    const int status = pclose(pipe);
    run.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    return run;
  }
  static nlohmann::json Parse(const CliRun& run) {
    return nlohmann::json::parse(LastLine(run.out), nullptr, /*allow_exceptions=*/false);
  }
};

TEST_F(CliAdmin, TokenLifecycleFromBootstrapToRevocation) {
  ASSERT_NO_FATAL_FAILURE(StartServer());
  // Bootstrap: no tokens yet, so the first admin token needs none.
  const CliRun created = Admin("token create --scope admin --description 'ops laptop' --json");
  ASSERT_EQ(created.exit_code, 0) << created.out;
  const auto admin = Parse(created);
  ASSERT_TRUE(admin.is_object()) << created.out;
  const std::string admin_secret = admin.value("secret", "");
  ASSERT_EQ(admin_secret.rfind("apt_", 0), 0u) << created.out;
  EXPECT_EQ(admin.value("scope", ""), "admin");

  // From now on a token is required: refused by the server is exit code 4.
  const CliRun anonymous = Admin("token list --json");
  EXPECT_EQ(anonymous.exit_code, 4) << anonymous.out;
  EXPECT_NE(anonymous.out.find("token"), std::string::npos) << anonymous.out;

  const CliRun reader_run =
      Admin("token create --scope reader --description dashboards --json", admin_secret);
  ASSERT_EQ(reader_run.exit_code, 0) << reader_run.out;
  const auto reader = Parse(reader_run);
  const std::string reader_secret = reader.value("secret", "");
  ASSERT_FALSE(reader_secret.empty());

  // The list shows both, never a secret; ACCELPOS_TOKEN works like --token.
  const CliRun listed = RunCliWithEnv("ACCELPOS_TOKEN=" + admin_secret,
                                      "admin token list --json --server " + server_.address());
  ASSERT_EQ(listed.exit_code, 0) << listed.out;
  const std::string& out = listed.out;
  const auto all = nlohmann::json::parse(LastLine(out), nullptr, false);
  ASSERT_TRUE(all.contains("tokens")) << out;
  ASSERT_EQ(all["tokens"].size(), 2u) << out;
  EXPECT_EQ(all["tokens"][1]["description"], "dashboards");
  EXPECT_EQ(out.find(admin_secret.substr(4)), std::string::npos);
  EXPECT_EQ(out.find(reader_secret.substr(4)), std::string::npos);

  // A reader may not administer.
  const CliRun denied = Admin("token create --scope admin", reader_secret);
  EXPECT_EQ(denied.exit_code, 4) << denied.out;
  EXPECT_NE(denied.out.find("admin"), std::string::npos) << denied.out;

  // Revocation takes effect at the next call.
  const CliRun revoked = Admin("token revoke " + reader.value("id", "") + " --json", admin_secret);
  ASSERT_EQ(revoked.exit_code, 0) << revoked.out;
  EXPECT_EQ(Parse(revoked).value("revoked", false), true) << revoked.out;
  const CliRun after =
      RunCli("sensor-set list --server " + server_.address() + " --token " + reader_secret);
  EXPECT_EQ(after.exit_code, 4) << after.out;
  EXPECT_NE(after.out.find("revoked"), std::string::npos) << after.out;
  const CliRun still = Admin("token list --all --json", admin_secret);
  ASSERT_EQ(still.exit_code, 0) << still.out;
  EXPECT_EQ(Parse(still)["tokens"].size(), 2u);
  EXPECT_EQ(Admin("token list --json", admin_secret).out.find(reader.value("id", "")),
            std::string::npos);
  EXPECT_EQ(Admin("token revoke tk-nope", admin_secret).exit_code, 4);
  // Usage errors exit 2 without contacting the server.
  EXPECT_EQ(Admin("token create").exit_code, 2);
}

TEST_F(CliAdmin, BackupWritesAnIntactDatabaseOnTheServer) {
  ASSERT_NO_FATAL_FAILURE(StartServer());
  ASSERT_EQ(RunCli("sensor-set create kept --units si --server " + server_.address()).exit_code, 0);
  const std::string backup = (dir_ / "backup.sqlite").string();
  const CliRun run = Admin("backup " + backup + " --json");
  ASSERT_EQ(run.exit_code, 0) << run.out;
  const auto j = Parse(run);
  EXPECT_EQ(j.value("path", ""), backup);
  ASSERT_TRUE(fs::exists(backup));
  EXPECT_EQ(j.value("bytes", std::int64_t{0}), static_cast<std::int64_t>(fs::file_size(backup)));
  // The copy opens as a database: the real server serves it, with the sensor set in it.
  accelpos::cli_testing::ServerProcess copy;
  std::string error;
  ASSERT_TRUE(copy.Start("127.0.0.1:0", backup, {}, &error)) << error;
  const CliRun got = RunCli("sensor-set get kept --json --server " + copy.address());
  EXPECT_EQ(got.exit_code, 0) << got.out;
  copy.Stop();
  // Never over an existing file.
  EXPECT_EQ(Admin("backup " + backup).exit_code, 4);
}

TEST_F(CliAdmin, TlsAndMutualTlsFlags) {
  const auto& certs = accelpos::tls_testing::Certificates();
  ASSERT_TRUE(certs.error.empty()) << certs.error;
  ASSERT_NO_FATAL_FAILURE(
      StartServer({"--tls-cert", certs.Path("server.pem"), "--tls-key", certs.Path("server.key"),
                   "--tls-client-ca", certs.Path("ca.pem")}));
  const std::string base = "health --timeout 5 --server " + server_.address();
  const std::string client =
      " --cert " + certs.Path("client.pem") + " --key " + certs.Path("client.key");
  const CliRun ok = RunCli(base + " --ca " + certs.Path("ca.pem") + client);
  EXPECT_EQ(ok.exit_code, 0) << ok.out;
  EXPECT_NE(ok.out.find("SERVING"), std::string::npos) << ok.out;
  // No TLS, no client certificate, or a client certificate from another CA: unreachable (3).
  EXPECT_EQ(RunCli(base).exit_code, 3);
  EXPECT_EQ(RunCli(base + " --ca " + certs.Path("ca.pem")).exit_code, 3);
  EXPECT_EQ(RunCli(base + " --ca " + certs.Path("ca.pem") + " --cert " +
                   certs.Path("rogue-client.pem") + " --key " + certs.Path("rogue-client.key"))
                .exit_code,
            3);
  // ACCELPOS_CA works like --ca; --cert without --key is a usage error.
  const CliRun env = RunCliWithEnv("ACCELPOS_CA=" + certs.Path("ca.pem"), base + client);
  EXPECT_EQ(env.exit_code, 0) << env.out;
  EXPECT_EQ(RunCli(base + " --ca " + certs.Path("ca.pem") + " --cert " + certs.Path("client.pem"))
                .exit_code,
            2);
  const CliRun status = RunCli("admin status --json --server " + server_.address() + " --ca " +
                               certs.Path("ca.pem") + client);
  ASSERT_EQ(status.exit_code, 0) << status.out;
  EXPECT_EQ(Parse(status).value("mutual_tls", false), true) << status.out;
}

}  // namespace
