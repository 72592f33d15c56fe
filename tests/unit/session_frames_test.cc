// Preparation done once: every view of a request is decoded once, resized once per size and
// unprojected once per workspace whoever reads it; a StreamPredict session's frames are prepared
// once across its calls (engine/session_frames.h), and what it prepares equals a fresh decode.
#include "engine/session_frames.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cstring>

#include "engine/observation.h"
#include "service/mapping.h"

namespace omnid {
namespace {

v1::Observation Frame(uint8_t shade, float metres) {
  v1::Observation o;
  for (int k = 0; k < 4; ++k) o.add_proprio(0.1f * k);
  for (const char* cam : {"front", "side"}) {
    auto& v = (*o.mutable_views())[cam];
    v.mutable_rgb()->set_encoding(v1::IMAGE_ENCODING_RGB8);
    v.mutable_rgb()->set_width(84);
    v.mutable_rgb()->set_height(84);
    std::string px(84 * 84 * 3, char(shade));
    for (size_t i = 0; i < px.size(); i += 7) px[i] = char(i % 251);
    v.mutable_rgb()->set_data(px);
    v.mutable_depth()->set_encoding(v1::DEPTH_ENCODING_FLOAT32_M);
    v.mutable_depth()->set_width(84);
    v.mutable_depth()->set_height(84);
    std::string d(84 * 84 * 4, '\0');
    for (int i = 0; i < 84 * 84; ++i) {
      const float z = metres + 0.001f * float(i % 13);
      std::memcpy(d.data() + 4 * i, &z, 4);
    }
    v.mutable_depth()->set_data(d);
    v.mutable_intrinsics()->set_fx(80);
    v.mutable_intrinsics()->set_fy(80);
    v.mutable_intrinsics()->set_cx(41.5f);
    v.mutable_intrinsics()->set_cy(41.5f);
    for (int k = 0; k < 16; ++k) v.add_extrinsics(k % 5 == 0 ? 1.0f : 0.0f);  // identity
  }
  return o;
}

InputSpec Rgb(const char* cam, int side) {
  InputSpec s;
  s.kind = OMNID_INPUT_RGB;
  s.name = std::string(cam) + "_rgb";
  s.cameras = {cam};
  s.height = s.width = side;
  return s;
}

InputSpec Cloud() {
  InputSpec s;
  s.kind = OMNID_INPUT_POINTCLOUD;
  s.name = "pc";
  s.cameras = {"front", "side"};
  s.num_points = 128;
  s.bounds_min = {-5, -5, 0};
  s.bounds_max = {5, 5, 5};
  return s;
}

// A request's inputs (kept alive for the bundle, which may decode from them again).
struct Request {
  std::vector<v1::Observation> protos;
  std::vector<ObservationInput> in;
  LimitsConfig limits;
  ObservationExpectations expect{2, 4};
  ObservationBundle bundle;

  Request(std::vector<v1::Observation> frames, std::vector<uint64_t> ids)
      : protos(std::move(frames)) {
    in.resize(protos.size());
    for (size_t i = 0; i < protos.size(); ++i) {
      ToObservationInput(protos[i], &in[i]);
      in[i].frame_id = ids.empty() ? 0 : ids[i];
    }
  }
  Status Decode(SessionFrames* session = nullptr) {
    return DecodeObservations(in, expect, limits, &bundle, session);
  }
  std::vector<PreparedInput> Prepare(const std::vector<InputSpec>& specs) {
    std::vector<PreparedInput> out;
    std::string missing;
    EXPECT_TRUE(PrepareInputs(specs, bundle, "e", &out, &missing).ok());
    EXPECT_TRUE(missing.empty()) << missing;
    return out;
  }
};

TEST(SharedPreparation, EachViewIsDecodedResizedAndUnprojectedOncePerRequest) {
  Request r({Frame(10, 1.0f), Frame(20, 1.1f)}, {});
  ASSERT_TRUE(r.Decode().ok());
  EXPECT_EQ(r.bundle.counts.decoded, 2 * 2 * 2);  // 2 frames x 2 views x (rgb, depth)
  // Three experts and a gate read the front camera at two sizes, and two read the point cloud.
  r.Prepare({Rgb("front", 42), Cloud()});
  r.Prepare({Rgb("front", 42), Rgb("side", 84)});
  r.Prepare({Rgb("front", 21), Cloud()});
  r.Prepare({Rgb("front", 42)});
  EXPECT_EQ(r.bundle.counts.decoded, 8);
  EXPECT_EQ(r.bundle.counts.resized, 2 * 2);      // front at 42 and at 21, per frame; 84 is as sent
  EXPECT_EQ(r.bundle.counts.unprojected, 2 * 2);  // front and side, per frame
}

TEST(SessionFramesTest, ACallDecodesOnlyItsNewestFrame) {
  SessionFrames session;
  const std::vector<InputSpec> specs{Rgb("front", 42), Rgb("side", 84), Cloud()};
  Request first({Frame(10, 1.0f), Frame(20, 1.1f)}, {1, 2});
  ASSERT_TRUE(first.Decode(&session).ok());
  const auto before = first.Prepare(specs);
  for (auto& f : first.bundle.steps) f->ReleasePixels();
  session.Retain({1, 2});
  EXPECT_EQ(first.bundle.counts.decoded, 8);

  Request second({Frame(20, 1.1f), Frame(30, 1.2f)}, {2, 3});
  ASSERT_TRUE(second.Decode(&session).ok());
  EXPECT_EQ(second.bundle.counts.reused_frames, 1);
  EXPECT_EQ(second.bundle.counts.decoded, 4);  // frame 3 only
  const auto got = second.Prepare(specs);
  EXPECT_EQ(second.bundle.counts.resized, 1);      // frame 3's front at 42
  EXPECT_EQ(second.bundle.counts.unprojected, 2);  // frame 3's two cameras

  Request fresh({Frame(20, 1.1f), Frame(30, 1.2f)}, {});
  ASSERT_TRUE(fresh.Decode().ok());
  const auto want = fresh.Prepare(specs);
  ASSERT_EQ(got.size(), want.size());
  for (size_t i = 0; i + 1 < got.size(); ++i) {  // the images: as a fresh decode
    EXPECT_EQ(got[i].shape, want[i].shape);
    EXPECT_EQ(got[i].u8, want[i].u8);
  }
  // A session frame's cloud is subsampled once: frame 2 at step 0 now is frame 2 at step 1 of the
  // call that first prepared it, whatever this call's seed.
  const size_t n = 128 * 3;
  const std::vector<float>&now = got.back().f32, &then = before.back().f32;
  EXPECT_TRUE(std::equal(now.begin(), now.begin() + long(n), then.begin() + long(n)));
}

TEST(SessionFramesTest, AFrameWhosePixelsWereReleasedIsDecodedAgainForANewSize) {
  SessionFrames session;
  Request first({Frame(10, 1.0f), Frame(20, 1.1f)}, {1, 2});
  ASSERT_TRUE(first.Decode(&session).ok());
  first.Prepare({Rgb("front", 42)});
  for (auto& f : first.bundle.steps) f->ReleasePixels();
  Request second({Frame(20, 1.1f), Frame(30, 1.2f)}, {2, 3});
  ASSERT_TRUE(second.Decode(&session).ok());
  const auto got = second.Prepare({Rgb("front", 28)});  // a size nobody asked for before
  Request fresh({Frame(20, 1.1f), Frame(30, 1.2f)}, {});
  ASSERT_TRUE(fresh.Decode().ok());
  EXPECT_EQ(got[0].u8, fresh.Prepare({Rgb("front", 28)})[0].u8);
}

TEST(SessionFramesTest, RetainDropsFramesAndTheirFeatures) {
  SessionFrames session;
  session.Insert(1, std::make_shared<PreparedFrame>());
  session.Insert(2, std::make_shared<PreparedFrame>());
  int owner = 0;
  session.PutFeatures(7, &owner, 1, {1.0f, 2.0f});
  std::vector<float> f;
  EXPECT_TRUE(session.GetFeatures(7, &owner, 1, &f));
  EXPECT_FALSE(session.GetFeatures(8, &owner, 1, &f));  // another generation
  session.Retain({2});
  EXPECT_EQ(session.size(), 1u);
  EXPECT_FALSE(session.GetFeatures(7, &owner, 1, &f));
  EXPECT_EQ(session.Find(1), nullptr);
}

}  // namespace
}  // namespace omnid
