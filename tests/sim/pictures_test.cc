#include "omnid/sim/pictures.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <opencv2/videoio.hpp>

#include "scene_fixtures.h"

namespace omnid::sim {
namespace {

ObservationFrame RenderedFrame() {
  auto env = testing::MakeEnv(TaskKind::kStack);
  env->Reset(1);
  return env->Observe(true);
}

TEST(Pictures, ComposedViewsPutCamerasSideBySideAndDepthBelow) {
  const ObservationFrame f = RenderedFrame();
  const cv::Mat both = ComposeViews(f, 2, true);
  EXPECT_EQ(both.cols, 3 * 84 * 2);
  EXPECT_EQ(both.rows, 2 * 84 * 2);
  const cv::Mat rgb_only = ComposeViews(f, 1, false);
  EXPECT_EQ(rgb_only.rows, 84);
  EXPECT_EQ(StackRows({both, rgb_only}).rows, 2 * 84 * 2 + 84);
}

TEST(Pictures, MasksAddARowAndALargerCameraIsShownAtTheCommonSize) {
  EnvConfig c;
  c.task = TaskKind::kStack;
  c.masks = true;
  c.camera_sizes["front"] = 168;
  std::string error;
  auto env = TabletopEnv::Create(c, &error);
  ASSERT_NE(env, nullptr) << error;
  env->Reset(1);
  const ObservationFrame f = env->Observe(true);
  const cv::Mat m = ComposeViews(f, 1, true);
  EXPECT_EQ(m.rows, 3 * 168);  // rgb, depth, masks; every view at the first (front) view's size
  EXPECT_EQ(m.cols, 3 * 168);
  // The mask row tints the red cube red (BGR: red channel high) somewhere in the front view.
  int red = 0;
  for (int r = 2 * 168; r < 3 * 168; ++r)
    for (int col = 0; col < 168; ++col) red += m.at<cv::Vec3b>(r, col) == cv::Vec3b(60, 60, 255);
  EXPECT_GT(red, 20);
}

TEST(Pictures, VideoRecorderWritesAnMp4ThatOpenCvReadsBack) {
  const ObservationFrame f = RenderedFrame();
  const auto path = std::filesystem::temp_directory_path() / "omnid_sim_video_test.mp4";
  {
    VideoRecorder video(path.string());
    for (int i = 0; i < 5; ++i) ASSERT_TRUE(video.Add(ComposeViews(f, 2, true)));
    video.Close();
  }
  cv::VideoCapture read(path.string());
  ASSERT_TRUE(read.isOpened());
  int frames = 0;
  cv::Mat m;
  while (read.read(m)) {
    EXPECT_EQ(m.cols, 3 * 84 * 2);
    ++frames;
  }
  EXPECT_EQ(frames, 5);
  std::filesystem::remove(path);
}

}  // namespace
}  // namespace omnid::sim
