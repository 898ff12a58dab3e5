// SqliteStore: API tokens (schema v4, table `tokens`). The store sees the SHA-256 of a
// secret, never the secret (service.md "Auth"); the server mints and hashes them.
#include <utility>

#include "storage/sqlite_connection.h"
#include "storage/sqlite_store.h"
#include "storage/sqlite_writer.h"

namespace accelpos::storage {

using sqlite::Connection;
using sqlite::Statement;

namespace {

#define ACCELPOS_TOKEN_COLUMNS \
  "id, secret_sha256, scope, description, created_by, created_us, revoked_us "

ApiToken TokenFromRow(const Statement& s) {
  ApiToken t;
  t.id = s.Text(0);
  t.secret_sha256 = s.Text(1);
  t.scope = s.Text(2);
  t.description = s.Text(3);
  t.created_by = s.Text(4);
  t.created_at_us = s.Int(5);
  t.revoked_at_us = s.OptionalInt(6);
  return t;
}

bool IsLowerHex64(const std::string& s) {
  if (s.size() != 64) return false;
  for (const char c : s) {
    if (!((c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'))) return false;
  }
  return true;
}

Result<ApiToken> ReadToken(Connection& c, const std::string& id) {
  ACCELPOS_ASSIGN_OR_RETURN(
      Statement stmt, c.Prepare("SELECT " ACCELPOS_TOKEN_COLUMNS "FROM tokens WHERE id = ?1"));
  stmt.Bind(1, id);
  ACCELPOS_ASSIGN_OR_RETURN(const bool found, stmt.Step());
  if (!found) return NotFound("token '" + id + "' does not exist");
  return TokenFromRow(stmt);
}

}  // namespace

Status SqliteStore::CreateToken(const ApiToken& token) {
  ACCELPOS_RETURN_IF_ERROR(CheckWritable("create a token"));
  if (token.id.empty()) return InvalidArgument("token: field 'id' must not be empty");
  if (token.scope.empty()) {
    return InvalidArgument("token '" + token.id + "': field 'scope' must not be empty");
  }
  if (!IsLowerHex64(token.secret_sha256)) {
    return InvalidArgument("token '" + token.id +
                           "': field 'secret_sha256' must be 64 lower-case hex characters");
  }
  const TimeUs now = Now();
  return writer_->Run([&](Connection& c) -> Status {
    ACCELPOS_ASSIGN_OR_RETURN(
        Statement ins,
        c.Prepare("INSERT INTO tokens (id, secret_sha256, scope, description, created_by, "
                  "created_us, revoked_us) VALUES (?1, ?2, ?3, ?4, ?5, ?6, NULL)"));
    ins.Bind(1, token.id)
        .Bind(2, token.secret_sha256)
        .Bind(3, token.scope)
        .Bind(4, token.description)
        .Bind(5, token.created_by)
        .Bind(6, now);
    if (Status s = ins.Run(); !s.ok()) {
      if (s.code() == StatusCode::kAlreadyExists) {
        // Either the id or the hash: the message must not say which hash (it is secret-derived).
        return AlreadyExists("token '" + token.id + "' (or one with the same secret) exists");
      }
      return s;
    }
    return Status::Ok();
  });
}

Result<std::vector<ApiToken>> SqliteStore::ListTokens() {
  ACCELPOS_ASSIGN_OR_RETURN(ReaderLease c, Reader());
  ACCELPOS_ASSIGN_OR_RETURN(Statement stmt, c->Prepare("SELECT " ACCELPOS_TOKEN_COLUMNS
                                                       "FROM tokens ORDER BY created_us, id"));
  std::vector<ApiToken> out;
  for (;;) {
    ACCELPOS_ASSIGN_OR_RETURN(const bool row, stmt.Step());
    if (!row) return out;
    out.push_back(TokenFromRow(stmt));
  }
}

Result<ApiToken> SqliteStore::RevokeToken(const std::string& id) {
  ACCELPOS_RETURN_IF_ERROR(CheckWritable("revoke a token"));
  const TimeUs now = Now();
  ApiToken revoked;
  ACCELPOS_RETURN_IF_ERROR(writer_->Run([&](Connection& c) -> Status {
    ACCELPOS_ASSIGN_OR_RETURN(
        Statement upd,
        c.Prepare("UPDATE tokens SET revoked_us = ?2 WHERE id = ?1 AND revoked_us IS NULL"));
    upd.Bind(1, id).Bind(2, now);
    ACCELPOS_RETURN_IF_ERROR(upd.Run());
    ACCELPOS_ASSIGN_OR_RETURN(revoked, ReadToken(c, id));
    return Status::Ok();
  }));
  return revoked;
}

Result<ApiToken> SqliteStore::FindTokenBySecretSha256(const std::string& secret_sha256) {
  ACCELPOS_ASSIGN_OR_RETURN(ReaderLease c, Reader());
  ACCELPOS_ASSIGN_OR_RETURN(Statement stmt, c->Prepare("SELECT " ACCELPOS_TOKEN_COLUMNS
                                                       "FROM tokens WHERE secret_sha256 = ?1"));
  stmt.Bind(1, secret_sha256);
  ACCELPOS_ASSIGN_OR_RETURN(const bool found, stmt.Step());
  if (!found) return NotFound("no token has this secret");
  return TokenFromRow(stmt);
}

Result<bool> SqliteStore::AnyTokenExists() {
  ACCELPOS_ASSIGN_OR_RETURN(ReaderLease c, Reader());
  ACCELPOS_ASSIGN_OR_RETURN(Statement stmt, c->Prepare("SELECT 1 FROM tokens LIMIT 1"));
  return stmt.Step();
}

}  // namespace accelpos::storage
