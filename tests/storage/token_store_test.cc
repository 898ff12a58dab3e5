// API tokens in the SQLite store (schema v4): round trip, revocation, lookup by hash,
// refusals, the migration from schema v3 and read-only files.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <string>

#include "storage/schema.h"
#include "storage/sqlite_connection.h"
#include "storage/sqlite_store.h"
#include "tests/storage/storage_testing.h"

namespace accelpos::storage {
namespace {

using testing::FakeClock;
using ::testing::HasSubstr;
using testing::TempDir;

// A syntactically valid SHA-256 hex digest made of one repeated digit.
std::string FakeHash(char digit) { return std::string(64, digit); }

ApiToken Token(const std::string& id, const std::string& scope, char hash_digit) {
  ApiToken t;
  t.id = id;
  t.scope = scope;
  t.description = "test " + id;
  t.secret_sha256 = FakeHash(hash_digit);
  t.created_by = "token tk-admin";
  return t;
}

class TokenStoreTest : public ::testing::Test {
 protected:
  void SetUp() override {
    options_.clock = clock_.AsFunction();
    auto store = SqliteStore::Open(dir_.File("tokens.db"), options_);
    ASSERT_TRUE(store.ok()) << store.status().ToString();
    store_ = std::move(store).value();
  }
  TempDir dir_;
  FakeClock clock_;
  StoreOptions options_;
  std::unique_ptr<SqliteStore> store_;
};

TEST_F(TokenStoreTest, FreshStoreHasNoTokens) {
  const auto any = store_->AnyTokenExists();
  ASSERT_TRUE(any.ok()) << any.status().ToString();
  EXPECT_FALSE(*any);
  const auto list = store_->ListTokens();
  ASSERT_TRUE(list.ok());
  EXPECT_TRUE(list->empty());
}

TEST_F(TokenStoreTest, CreatedTokenRoundTripsAndIsFoundByItsHash) {
  ASSERT_TRUE(store_->CreateToken(Token("tk-1", "reader", 'a')).ok());
  clock_.Set(FakeClock::kStart + 10);
  ASSERT_TRUE(store_->CreateToken(Token("tk-2", "gateway:rig", 'b')).ok());
  EXPECT_TRUE(*store_->AnyTokenExists());

  const auto found = store_->FindTokenBySecretSha256(FakeHash('b'));
  ASSERT_TRUE(found.ok()) << found.status().ToString();
  ApiToken expected = Token("tk-2", "gateway:rig", 'b');
  expected.created_at_us = FakeClock::kStart + 10;
  EXPECT_EQ(*found, expected);

  const auto list = store_->ListTokens();
  ASSERT_TRUE(list.ok());
  ASSERT_EQ(list->size(), 2u);
  EXPECT_EQ((*list)[0].id, "tk-1");  // by creation time
  EXPECT_EQ((*list)[1].id, "tk-2");

  EXPECT_EQ(store_->FindTokenBySecretSha256(FakeHash('c')).status().code(), StatusCode::kNotFound);
}

TEST_F(TokenStoreTest, RevokedTokenIsKeptWithItsFirstRevocationTime) {
  ASSERT_TRUE(store_->CreateToken(Token("tk-1", "admin", 'a')).ok());
  clock_.Set(FakeClock::kStart + 100);
  const auto revoked = store_->RevokeToken("tk-1");
  ASSERT_TRUE(revoked.ok()) << revoked.status().ToString();
  EXPECT_TRUE(revoked->revoked());
  EXPECT_EQ(*revoked->revoked_at_us, FakeClock::kStart + 100);

  clock_.Set(FakeClock::kStart + 200);
  const auto again = store_->RevokeToken("tk-1");
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(*again->revoked_at_us, FakeClock::kStart + 100);

  const auto found = store_->FindTokenBySecretSha256(FakeHash('a'));
  ASSERT_TRUE(found.ok());
  EXPECT_TRUE(found->revoked());
  // Revoking every token keeps authentication on (auth.h).
  EXPECT_TRUE(*store_->AnyTokenExists());
  EXPECT_EQ(store_->RevokeToken("tk-unknown").status().code(), StatusCode::kNotFound);
}

TEST_F(TokenStoreTest, RefusesDuplicatesAndBadFields) {
  ASSERT_TRUE(store_->CreateToken(Token("tk-1", "admin", 'a')).ok());
  EXPECT_EQ(store_->CreateToken(Token("tk-1", "admin", 'b')).code(), StatusCode::kAlreadyExists);
  EXPECT_EQ(store_->CreateToken(Token("tk-2", "admin", 'a')).code(), StatusCode::kAlreadyExists);

  ApiToken bad = Token("tk-3", "admin", 'c');
  bad.secret_sha256 = "ABC";
  Status s = store_->CreateToken(bad);
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("secret_sha256"));
  bad.secret_sha256 = std::string(64, 'A');  // upper case is not what HashTokenSecret writes
  EXPECT_EQ(store_->CreateToken(bad).code(), StatusCode::kInvalidArgument);
  EXPECT_THAT(store_->CreateToken(Token("", "admin", 'd')).message(), HasSubstr("'id'"));
  EXPECT_THAT(store_->CreateToken(Token("tk-4", "", 'd')).message(), HasSubstr("'scope'"));
  EXPECT_EQ(store_->ListTokens()->size(), 1u);
}

TEST(TokenStoreMigration, SchemaV3FileGainsTheTokenTableAndKeepsItsData) {
  TempDir dir;
  const std::string path = dir.File("v3.db");
  {
    auto c = sqlite::Connection::Open(path, false, 1000);
    ASSERT_TRUE(c.ok());
    ASSERT_TRUE(sqlite::Migrate(**c, 3).ok());
    ASSERT_TRUE(
        (*c)->ExecScript("INSERT INTO sensor_sets VALUES ('old', 'd', 'volts', 9.81, 1, 1)").ok());
  }
  {
    auto store = SqliteStore::Open(path, {});
    ASSERT_TRUE(store.ok()) << store.status().ToString();
    EXPECT_TRUE((*store)->GetSensorSet("old").ok());
    EXPECT_FALSE(*(*store)->AnyTokenExists());
    ASSERT_TRUE((*store)->CreateToken(Token("tk-1", "admin", 'e')).ok());
  }
  auto c = sqlite::Connection::Open(path, true, 1000);
  ASSERT_TRUE(c.ok());
  EXPECT_EQ(*(*c)->QueryInt("PRAGMA user_version"), sqlite::kSchemaVersion);
  EXPECT_EQ(*(*c)->QueryInt("SELECT count(*) FROM tokens"), 1);
}

TEST(TokenStoreReadOnly, ReadsWorkAndWritesFailClearly) {
  TempDir dir;
  const std::string path = dir.File("ro.db");
  {
    auto store = SqliteStore::Open(path, {});
    ASSERT_TRUE(store.ok());
    ASSERT_TRUE((*store)->CreateToken(Token("tk-1", "reader", 'f')).ok());
  }
  auto store = SqliteStore::Open("file:" + path + "?mode=ro", {});
  ASSERT_TRUE(store.ok()) << store.status().ToString();
  EXPECT_TRUE((*store)->FindTokenBySecretSha256(FakeHash('f')).ok());
  const Status s = (*store)->CreateToken(Token("tk-2", "reader", '0'));
  EXPECT_EQ(s.code(), StatusCode::kFailedPrecondition);
  EXPECT_THAT(s.message(), HasSubstr("read-only"));
  EXPECT_EQ((*store)->RevokeToken("tk-1").status().code(), StatusCode::kFailedPrecondition);
}

}  // namespace
}  // namespace accelpos::storage
