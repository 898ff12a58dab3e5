#include "core/io/sha256.h"

#include <gtest/gtest.h>

#include "tests/core/io/io_testing.h"

namespace accelpos {
namespace {

// FIPS 180-2, Appendix B.
constexpr const char* kAbcDigest =
    "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad";
constexpr const char* k448BitDigest =
    "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1";
constexpr const char* kMillionADigest =
    "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0";
constexpr const char* kEmptyDigest =
    "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855";

TEST(Sha256, FipsVectors) {
  EXPECT_EQ(Sha256Hex("abc"), kAbcDigest);
  EXPECT_EQ(Sha256Hex("abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq"), k448BitDigest);
  EXPECT_EQ(Sha256Hex(std::string(1000000, 'a')), kMillionADigest);
  EXPECT_EQ(Sha256Hex(""), kEmptyDigest);
}

TEST(Sha256, StreamingInOddPiecesEqualsOneShot) {
  const std::string million(1000000, 'a');
  Sha256 sha;
  std::size_t pos = 0;
  for (std::size_t piece = 1; pos < million.size(); piece = piece * 7 % 251 + 1) {
    const std::size_t n = std::min(piece, million.size() - pos);
    sha.Update(million.data() + pos, n);
    pos += n;
  }
  EXPECT_EQ(Sha256::ToHex(sha.Final()), kMillionADigest);
  sha.Reset();
  sha.Update("abc");
  EXPECT_EQ(Sha256::ToHex(sha.Final()), kAbcDigest);
}

TEST(Sha256, FileDigestEqualsBytesDigest) {
  testing::ScratchDir dir;
  testing::WriteTextFile(dir.Path("abc.txt"), "abc");
  Result<std::string> hex = Sha256FileHex(dir.Path("abc.txt"));
  ASSERT_TRUE(hex.ok()) << hex.status().ToString();
  EXPECT_EQ(*hex, kAbcDigest);
  EXPECT_EQ(Sha256FileHex(dir.Path("missing")).status().code(), StatusCode::kNotFound);
}

}  // namespace
}  // namespace accelpos
