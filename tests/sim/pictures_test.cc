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
