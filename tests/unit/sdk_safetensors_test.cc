// The plugin SDK's safetensors reader (plugins/sdk/omnid_safetensors.hpp) on hand-written files:
// any tensor order, gaps, metadata and dtype conversion are accepted; files that lie about their
// sizes are refused with the cause.
#include <gtest/gtest.h>

#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "omnid_safetensors.hpp"

namespace omnid::sdk {
namespace {

std::string WriteFile(const std::string& name, const std::string& header, const std::string& data) {
  const auto path = (std::filesystem::temp_directory_path() / name).string();
  std::ofstream f(path, std::ios::binary);
  const uint64_t n = header.size();
  f.write(reinterpret_cast<const char*>(&n), 8);
  f << header << data;
  return path;
}

std::string Bytes(const void* p, size_t n) {
  return std::string(static_cast<const char*>(p), n);
}

TEST(SafetensorsReader, ReadsTensorsInAnyOrderWithGapsAndMetadata) {
  const float a[3] = {1.5f, -2.0f, 3.25f};
  const uint16_t h[2] = {0x3c00, 0xc000};  // F16 1.0, -2.0
  const uint16_t bf[1] = {0x4049};         // BF16 3.140625
  const int64_t t[2] = {7, -9};
  // Data: 4 bytes of padding, then b (F16), then a (F32), bf (BF16), t (I64).
  std::string data(4, '\0');
  data += Bytes(h, 4) + Bytes(a, 12) + Bytes(bf, 2) + Bytes(t, 16);
  const std::string header = R"({"__metadata__":{"format":"omnid-dp-native/1"},)"
                             R"("z.a":{"dtype":"F32","shape":[3],"data_offsets":[8,20]},)"
                             R"("b":{"dtype":"F16","shape":[1,2],"data_offsets":[4,8]},)"
                             R"("bf":{"dtype":"BF16","shape":[],"data_offsets":[20,22]},)"
                             R"("t":{"dtype":"I64","shape":[2],"data_offsets":[22,38]}}   )";
  const auto f = SafetensorsFile::Read(WriteFile("omnid_sdk_st_ok.safetensors", header, data));
  EXPECT_EQ(f.metadata().at("format"), "omnid-dp-native/1");
  EXPECT_EQ(f.floats("z.a"), (std::vector<float>{1.5f, -2.0f, 3.25f}));
  EXPECT_EQ(f.entry("b").shape, (std::vector<int64_t>{1, 2}));
  EXPECT_EQ(f.floats("b"), (std::vector<float>{1.0f, -2.0f}));
  EXPECT_EQ(f.floats("bf"), (std::vector<float>{3.140625f}));
  EXPECT_EQ(f.ints("t"), (std::vector<int64_t>{7, -9}));
}

TEST(SafetensorsReader, RefusesOffsetsThatDoNotMatchTheShape) {
  const std::string header = R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,4]}})";
  const auto path = WriteFile("omnid_sdk_st_bad.safetensors", header, std::string(8, '\0'));
  try {
    SafetensorsFile::Read(path);
    FAIL() << "accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("tensor 'a': 4 bytes for F32 [2]"), std::string::npos)
        << e.what();
  }
}

TEST(SafetensorsReader, RefusesATruncatedFile) {
  const std::string header = R"({"a":{"dtype":"F32","shape":[4],"data_offsets":[0,16]}})";
  const auto path = WriteFile("omnid_sdk_st_trunc.safetensors", header, std::string(8, '\0'));
  EXPECT_THROW(SafetensorsFile::Read(path), std::runtime_error);
  const auto path2 = WriteFile("omnid_sdk_st_hdr.safetensors", std::string(64, '{'), "");
  EXPECT_THROW(SafetensorsFile::Read(path2), std::runtime_error);
}

// 4 x 2^62 x 4 bytes wraps to 0 in 64 bits: a shape whose size overflows must not pass as empty.
TEST(SafetensorsReader, RefusesAShapeWhoseSizeOverflows) {
  std::string file(8, '\0');
  const std::string header =
      R"({"a":{"dtype":"F32","shape":[4611686018427387904,4],"data_offsets":[0,0]}})";
  const uint64_t n = header.size();
  std::memcpy(file.data(), &n, 8);
  file += header;
  EXPECT_THROW(SafetensorsFile::Parse("overflow", file), std::runtime_error);
}

}  // namespace
}  // namespace omnid::sdk
