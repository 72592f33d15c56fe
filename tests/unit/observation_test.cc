#include "engine/observation.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <functional>
#include <opencv2/imgcodecs.hpp>

#include "service/mapping.h"

namespace omnid {
namespace {

using Obs = google::protobuf::RepeatedPtrField<v1::Observation>;

v1::Image RawRgb(int w, int h, uint8_t value = 100) {
  v1::Image img;
  img.set_encoding(v1::IMAGE_ENCODING_RGB8);
  img.set_width(uint32_t(w));
  img.set_height(uint32_t(h));
  img.set_data(std::string(size_t(w) * h * 3, char(value)));
  return img;
}

v1::DepthImage RawDepth(int w, int h, float metres) {
  v1::DepthImage d;
  d.set_encoding(v1::DEPTH_ENCODING_FLOAT32_M);
  d.set_width(uint32_t(w));
  d.set_height(uint32_t(h));
  std::string data(size_t(w) * h * 4, '\0');
  for (int i = 0; i < w * h; ++i) std::memcpy(data.data() + 4 * i, &metres, 4);
  d.set_data(data);
  return d;
}

Obs History(int n, int proprio = 4) {
  Obs obs;
  for (int i = 0; i < n; ++i) {
    auto* o = obs.Add();
    for (int k = 0; k < proprio; ++k) o->add_proprio(0.1f * k);
    auto& v = (*o->mutable_views())["front"];
    *v.mutable_rgb() = RawRgb(84, 84);
    *v.mutable_depth() = RawDepth(84, 84, 1.0f);
    v.mutable_intrinsics()->set_fx(100);
    v.mutable_intrinsics()->set_fy(100);
    v.mutable_intrinsics()->set_cx(41.5f);
    v.mutable_intrinsics()->set_cy(41.5f);
    for (int k = 0; k < 16; ++k) v.add_extrinsics(k % 5 == 0 ? 1.0f : 0.0f);  // identity
  }
  return obs;
}

Status Decode(const Obs& obs, ObservationBundle* b = nullptr, int n_steps = 2) {
  ObservationExpectations e;
  e.n_steps = n_steps;
  e.proprio_dim = 4;
  LimitsConfig limits;
  limits.max_views = 2;
  limits.max_history = 4;
  ObservationBundle local;
  std::vector<ObservationInput> in(size_t(obs.size()));
  for (int i = 0; i < obs.size(); ++i) ToObservationInput(obs[i], &in[size_t(i)]);
  return DecodeObservations(in, e, limits, b ? b : &local);
}

TEST(Observation, AcceptsAWellFormedHistory) {
  ObservationBundle b;
  ASSERT_TRUE(Decode(History(3), &b).ok());
  ASSERT_EQ(b.steps.size(), 2u);  // the last n_steps
  EXPECT_EQ(b.first_index, 1);
  EXPECT_EQ(b.steps[0]->obs.views.at("front").rgb.cols, 84);
}

TEST(Observation, RawSizeMismatchNamesTheField) {
  Obs obs = History(2);
  (*obs[1].mutable_views())["front"].mutable_rgb()->set_data(std::string(10, 'x'));
  EXPECT_EQ(Decode(obs).message(),
            "observations[1].views[\"front\"].rgb.data: RGB8 84x84 needs 21168 bytes, got 10");
}

TEST(Observation, FourChannelsAreCalledOut) {
  Obs obs = History(2);
  (*obs[0].mutable_views())["front"].mutable_rgb()->set_data(std::string(84 * 84 * 4, 'x'));
  EXPECT_NE(Decode(obs).message().find("(4 channels? RGB8 needs 3)"), std::string::npos);
}

TEST(Observation, DepthOfAnotherSizeThanRgb) {
  Obs obs = History(2);
  *(*obs[1].mutable_views())["front"].mutable_depth() = RawDepth(64, 64, 1.0f);
  EXPECT_EQ(Decode(obs).message(),
            "observations[1].views[\"front\"].depth: expected 84x84 (the size of rgb), got 64x64");
}

TEST(Observation, UnknownEncoding) {
  Obs obs = History(2);
  (*obs[0].mutable_views())["front"].mutable_rgb()->set_encoding(v1::IMAGE_ENCODING_UNSPECIFIED);
  EXPECT_NE(Decode(obs).message().find(
                "observations[0].views[\"front\"].rgb.encoding: expected RGB8, PNG or JPEG"),
            std::string::npos);
}

TEST(Observation, CorruptPng) {
  Obs obs = History(2);
  auto* rgb = (*obs[0].mutable_views())["front"].mutable_rgb();
  rgb->set_encoding(v1::IMAGE_ENCODING_PNG);
  rgb->set_data("\x89PNG garbage");
  EXPECT_NE(Decode(obs).message().find("rgb.data: not a decodable PNG"), std::string::npos);
}

TEST(Observation, GrayPngHasTheWrongChannelCount) {
  cv::Mat gray(84, 84, CV_8UC1, cv::Scalar(5));
  std::vector<uchar> buf;
  cv::imencode(".png", gray, buf);
  Obs obs = History(2);
  auto* rgb = (*obs[0].mutable_views())["front"].mutable_rgb();
  rgb->set_encoding(v1::IMAGE_ENCODING_PNG);
  rgb->set_data(std::string(buf.begin(), buf.end()));
  EXPECT_NE(Decode(obs).message().find("rgb: expected 3 channels (RGB), got 1"), std::string::npos);
}

TEST(Observation, PngRgbDecodesToRgbOrder) {
  cv::Mat bgr(84, 84, CV_8UC3, cv::Scalar(10, 20, 30));  // B, G, R
  std::vector<uchar> buf;
  cv::imencode(".png", bgr, buf);
  Obs obs = History(2);
  auto* rgb = (*obs[1].mutable_views())["front"].mutable_rgb();
  rgb->set_encoding(v1::IMAGE_ENCODING_PNG);
  rgb->set_data(std::string(buf.begin(), buf.end()));
  ObservationBundle b;
  ASSERT_TRUE(Decode(obs, &b).ok());
  const cv::Vec3b px = b.steps[1]->obs.views.at("front").rgb.at<cv::Vec3b>(0, 0);
  EXPECT_EQ(px[0], 30);
  EXPECT_EQ(px[2], 10);
}

TEST(Observation, NonFiniteValuesAreRefused) {
  Obs obs = History(2);
  obs[1].set_proprio(2, std::nanf(""));
  EXPECT_EQ(Decode(obs).message(), "observations[1].proprio: non-finite value");
  Obs obs2 = History(2);
  *(*obs2[0].mutable_views())["front"].mutable_depth() = RawDepth(84, 84, INFINITY);
  EXPECT_NE(Decode(obs2).message().find("non-finite depth"), std::string::npos);
}

TEST(Observation, ProprioLength) {
  EXPECT_EQ(Decode(History(2, 3)).message(), "observations[0].proprio: expected 4 values, got 3");
}

TEST(Observation, TooManyViews) {
  Obs obs = History(2);
  (*obs[0].mutable_views())["side"] = (*obs[0].mutable_views())["front"];
  (*obs[0].mutable_views())["wrist"] = (*obs[0].mutable_views())["front"];
  EXPECT_EQ(Decode(obs).message(), "observations[0].views: 3 views exceed limits.max_views (2)");
}

TEST(Observation, HistoryLength) {
  EXPECT_EQ(Decode(History(1)).message(), "observations: expected at least 2 (n_obs_steps), got 1");
  EXPECT_EQ(Decode(History(5)).message(),
            "observations: 5 observations exceed limits.max_history (4)");
  EXPECT_NE(Decode(Obs()).message().find("observations: empty"), std::string::npos);
}

TEST(Observation, ExtrinsicsNeedSixteenValues) {
  Obs obs = History(2);
  (*obs[1].mutable_views())["front"].clear_extrinsics();
  (*obs[1].mutable_views())["front"].add_extrinsics(1.0f);
  EXPECT_EQ(
      Decode(obs).message(),
      "observations[1].views[\"front\"].extrinsics: expected 16 values (4x4 row-major), got 1");
}

TEST(PrepareInputs, MissingViewIsReportedNotAnError) {
  Obs obs = History(2);
  ObservationBundle b;
  ASSERT_TRUE(Decode(obs, &b).ok());
  InputSpec spec;
  spec.kind = OMNID_INPUT_RGB;
  spec.name = "wrist.rgb";
  spec.cameras = {"wrist"};
  spec.height = spec.width = 84;
  std::vector<PreparedInput> out;
  std::string missing;
  ASSERT_TRUE(PrepareInputs({spec}, b, "e", &out, &missing).ok());
  EXPECT_EQ(missing, "camera 'wrist' rgb missing");
}

TEST(PrepareInputs, ResizesToTheDeclaredSize) {
  ObservationBundle b;
  ASSERT_TRUE(Decode(History(2), &b).ok());
  InputSpec spec;
  spec.kind = OMNID_INPUT_RGB;
  spec.name = "front.rgb";
  spec.cameras = {"front"};
  spec.height = spec.width = 42;
  std::vector<PreparedInput> out;
  std::string missing;
  ASSERT_TRUE(PrepareInputs({spec}, b, "e", &out, &missing).ok());
  ASSERT_TRUE(missing.empty());
  EXPECT_EQ(out[0].shape, (std::vector<int64_t>{2, 42, 42, 3}));
  EXPECT_EQ(out[0].u8[0], 100);
}

TEST(PrepareInputs, RefusesAnotherAspectRatio) {
  ObservationBundle b;
  ASSERT_TRUE(Decode(History(2), &b).ok());
  InputSpec spec;
  spec.kind = OMNID_INPUT_RGB;
  spec.name = "front.rgb";
  spec.cameras = {"front"};
  spec.height = 84;
  spec.width = 128;
  std::vector<PreparedInput> out;
  std::string missing;
  Status s = PrepareInputs({spec}, b, "e", &out, &missing);
  EXPECT_EQ(s.message(),
            "observations[0].views[\"front\"].rgb: expected the aspect ratio of 128x84, got 84x84");
}

v1::MaskImage RawMask(int w, int h, const std::function<uint8_t(int, int)>& label) {
  v1::MaskImage m;
  m.set_encoding(v1::MASK_ENCODING_LABEL8);
  m.set_width(uint32_t(w));
  m.set_height(uint32_t(h));
  std::string data(size_t(w) * h, '\0');
  for (int r = 0; r < h; ++r)
    for (int c = 0; c < w; ++c) data[size_t(r) * w + c] = char(label(r, c));
  m.set_data(data);
  return m;
}

InputSpec MaskSpec(int size) {
  InputSpec spec;
  spec.kind = OMNID_INPUT_MASK;
  spec.name = "front_mask";
  spec.cameras = {"front"};
  spec.height = spec.width = size;
  return spec;
}

TEST(Masks, ResizeNearestSoLabelsStayLabels) {
  // Left half label 1, right half label 2: an area resize would blend them into 1.5s.
  Obs obs = History(2);
  for (int i = 0; i < 2; ++i)
    *(*obs[i].mutable_views())["front"].mutable_mask() =
        RawMask(84, 84, [](int, int c) { return c < 42 ? 1 : 2; });
  ObservationBundle b;
  ASSERT_TRUE(Decode(obs, &b).ok());
  std::vector<PreparedInput> out;
  std::string missing;
  ASSERT_TRUE(PrepareInputs({MaskSpec(42)}, b, "e", &out, &missing).ok());
  ASSERT_TRUE(missing.empty());
  EXPECT_EQ(out[0].dtype, OMNID_DTYPE_U8);
  EXPECT_EQ(out[0].shape, (std::vector<int64_t>{2, 42, 42}));
  for (int c = 0; c < 42; ++c) EXPECT_EQ(out[0].u8[size_t(c)], c < 21 ? 1 : 2) << c;
}

TEST(Masks, APngMaskDecodesToTheSameLabels) {
  cv::Mat labels(84, 84, CV_8UC1, cv::Scalar(0));
  labels(cv::Rect(10, 20, 5, 5)).setTo(2);
  std::vector<uchar> buf;
  cv::imencode(".png", labels, buf);
  Obs obs = History(2);
  for (int i = 0; i < 2; ++i) {
    auto* m = (*obs[i].mutable_views())["front"].mutable_mask();
    m->set_encoding(v1::MASK_ENCODING_PNG);
    m->set_data(std::string(buf.begin(), buf.end()));
  }
  ObservationBundle b;
  ASSERT_TRUE(Decode(obs, &b).ok());
  const cv::Mat& got = b.steps[1]->obs.views.at("front").mask;
  ASSERT_EQ(got.type(), CV_8UC1);
  EXPECT_EQ(got.at<uint8_t>(22, 12), 2);
  EXPECT_EQ(got.at<uint8_t>(0, 0), 0);
  EXPECT_EQ(cv::countNonZero(got), 25);
}

TEST(Masks, BadMasksNameTheField) {
  Obs obs = History(2);
  *(*obs[1].mutable_views())["front"].mutable_mask() = RawMask(42, 42, [](int, int) { return 1; });
  EXPECT_EQ(Decode(obs).message(),
            "observations[1].views[\"front\"].mask: expected 84x84 (the size of rgb), got 42x42");
  auto* m = (*obs[1].mutable_views())["front"].mutable_mask();
  *m = RawMask(84, 84, [](int, int) { return 1; });
  m->set_data(m->data().substr(10));
  EXPECT_NE(Decode(obs).message().find("views[\"front\"].mask.data: LABEL8 84x84 needs 7056 bytes"),
            std::string::npos);
  m->set_encoding(v1::MaskEncoding(9));
  EXPECT_NE(Decode(obs).message().find("mask.encoding: expected LABEL8 or PNG, got 9"),
            std::string::npos);
  cv::Mat rgb(84, 84, CV_8UC3, cv::Scalar(1, 2, 3));  // a colour PNG is not a label map
  std::vector<uchar> buf;
  cv::imencode(".png", rgb, buf);
  m->set_encoding(v1::MASK_ENCODING_PNG);
  m->set_data(std::string(buf.begin(), buf.end()));
  EXPECT_NE(Decode(obs).message().find("mask: expected an 8-bit single-channel PNG of labels"),
            std::string::npos);
}

TEST(Masks, AViewWithoutAMaskIsMissingNotAnError) {
  Obs obs = History(2);
  *(*obs[1].mutable_views())["front"].mutable_mask() = RawMask(84, 84, [](int, int) { return 1; });
  ObservationBundle b;
  ASSERT_TRUE(Decode(obs, &b).ok());  // the older frame has none
  std::vector<PreparedInput> out;
  std::string missing;
  ASSERT_TRUE(PrepareInputs({MaskSpec(84)}, b, "e", &out, &missing).ok());
  EXPECT_EQ(missing, "camera 'front' mask missing");
}

TEST(PointCloud, UnprojectsAPlaneThroughTheExtrinsics) {
  DecodedView v;
  v.depth = cv::Mat(5, 5, CV_32FC1, cv::Scalar(2.0f));
  v.depth.at<float>(0, 0) = 0.0f;  // no return: dropped
  v.has_intrinsics = true;
  v.fx = v.fy = 2.0f;
  v.cx = v.cy = 2.0f;
  v.world_from_camera(0, 3) = 1.0f;  // camera 1 m along world x
  std::vector<Eigen::Vector3f> pts;
  UnprojectDepth(v, {-10, -10, -10}, {10, 10, 10}, &pts);
  ASSERT_EQ(pts.size(), 24u);
  // Pixel (u=4, v=2) is the last of row 2: x = (4 - 2) * 2 / 2 = 2 in the camera, 3 in the world.
  const Eigen::Vector3f p = pts[2 * 5 + 4 - 1];
  EXPECT_FLOAT_EQ(p.x(), 3.0f);
  EXPECT_FLOAT_EQ(p.y(), 0.0f);
  EXPECT_FLOAT_EQ(p.z(), 2.0f);
  std::vector<Eigen::Vector3f> cropped;
  UnprojectDepth(v, {0, -10, -10}, {2.5f, 10, 10}, &cropped);
  EXPECT_EQ(cropped.size(), 15u);  // columns u = 0 (world x = -1) and u = 4 (x = 3) fall outside
}

TEST(PointCloud, MissingExtrinsicsAreRefusedNamingTheField) {
  Obs obs = History(2);
  for (auto& o : obs) (*o.mutable_views())["front"].clear_extrinsics();
  ObservationBundle b;
  ASSERT_TRUE(Decode(obs, &b).ok());
  InputSpec spec;
  spec.kind = OMNID_INPUT_POINTCLOUD;
  spec.name = "pc";
  spec.cameras = {"front"};
  spec.num_points = 64;
  spec.bounds_min = {-5, -5, -5};
  spec.bounds_max = {5, 5, 5};
  std::vector<PreparedInput> out;
  std::string missing;
  const Status s = PrepareInputs({spec}, b, "lift_pc", &out, &missing);
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(s.message().rfind("observations[0].views[\"front\"].extrinsics: required for the "
                              "point cloud of 'lift_pc'",
                              0),
            0u)
      << s.message();
}

TEST(PointCloud, SubsamplesToAFixedCountDeterministically) {
  ObservationBundle b;
  ASSERT_TRUE(Decode(History(2), &b).ok());
  b.seed = 5;
  InputSpec spec;
  spec.kind = OMNID_INPUT_POINTCLOUD;
  spec.name = "pc";
  spec.cameras = {"front"};
  spec.num_points = 64;
  spec.bounds_min = {-5, -5, -5};
  spec.bounds_max = {5, 5, 5};
  std::vector<PreparedInput> a, c;
  std::string missing;
  ASSERT_TRUE(PrepareInputs({spec}, b, "e", &a, &missing).ok());
  ASSERT_TRUE(PrepareInputs({spec}, b, "e", &c, &missing).ok());
  EXPECT_EQ(a[0].shape, (std::vector<int64_t>{2, 64, 3}));
  EXPECT_EQ(a[0].f32, c[0].f32);
  for (int i = 0; i < 64; ++i) EXPECT_FLOAT_EQ(a[0].f32[size_t(i) * 3 + 2], 1.0f);
}

}  // namespace
}  // namespace omnid
