// The camera-moved check (daemon/pipeline/camera_moved.h) against its own
// null: on a static, textured scene with sensor noise, a frame swamped by
// noise makes phase correlation return a large shift that is not found again
// at half the resolution; that must not count as a move, while a real 2-pixel
// move of the same scene must.
#include "daemon/pipeline/camera_moved.h"

#include <cmath>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

namespace umbra {
namespace {

// A smooth random texture (the static scene), float, 96 x 96.
cv::Mat Scene(cv::RNG& rng) {
  cv::Mat noise(96, 96, CV_32F);
  rng.fill(noise, cv::RNG::NORMAL, 0.5, 0.25);
  cv::Mat smooth;
  cv::GaussianBlur(noise, smooth, cv::Size(0, 0), 3);
  cv::normalize(smooth, smooth, 0.1, 0.9, cv::NORM_MINMAX);  // a scene with contrast, as a real view has
  return smooth;
}

cv::Mat Frame(const cv::Mat& scene, cv::RNG& rng, double sigma, double shift_x = 0) {
  cv::Mat moved = scene.clone();  // warpAffine must not write into the scene it reads
  if (shift_x != 0) {
    const cv::Mat m = (cv::Mat_<double>(2, 3) << 1, 0, shift_x, 0, 1, 0);
    cv::warpAffine(scene, moved, m, scene.size(), cv::INTER_LINEAR, cv::BORDER_REFLECT);
  }
  cv::Mat noise(scene.size(), CV_32F);
  rng.fill(noise, cv::RNG::NORMAL, 0, sigma);
  return cv::Mat(moved + noise);  // a linear float frame (as from an EXR recording)
}

CameraMovedCheck Referenced(const cv::Mat& scene, cv::RNG& rng) {
  CameraMovedCheck check(CameraMovedOptions{1, 1.0});
  for (int i = 0; i < 8; ++i) check.Collect(Frame(scene, rng, 0.01));
  check.Finish();
  return check;
}

TEST(CameraMoved, MeasuresItsNullOnTheReferenceFrames) {
  cv::RNG rng(3);
  const cv::Mat scene = Scene(rng);
  const CameraMovedCheck check = Referenced(scene, rng);
  EXPECT_EQ(check.null().frames, 8);
  EXPECT_LT(check.null().rms_shift_px, 0.2) << "static frames: the reference's own shifts are small";
  EXPECT_GT(check.null().median_response, 0.3) << "a static textured scene correlates with a sharp peak";
  EXPECT_DOUBLE_EQ(check.null().threshold_px, 1.0) << "the configured threshold stands when the null is small";
}

TEST(CameraMoved, AFrameSwampedByNoiseIsNotAMove) {
  cv::RNG rng(5);
  const cv::Mat scene = Scene(rng);
  CameraMovedCheck check = Referenced(scene, rng);
  int large_shifts = 0;
  for (int i = 0; i < 20; ++i) {
    const ShiftCheck r = check.Check(Frame(scene, rng, 2.0), "test", i);
    ASSERT_TRUE(r.checked);
    if (std::hypot(r.shift_x_px, r.shift_y_px) > 1.0) ++large_shifts;
    EXPECT_FALSE(r.moved_now) << "frame " << i << ": shift (" << r.shift_x_px << ", " << r.shift_y_px << ")";
  }
  EXPECT_GT(large_shifts, 0) << "the test needs frames where the estimator alone would have said 'moved'";
  EXPECT_FALSE(check.moved());
}

TEST(CameraMoved, ARealTwoPixelMoveIsFoundAtTheFirstCheck) {
  cv::RNG rng(7);
  const cv::Mat scene = Scene(rng);
  CameraMovedCheck check = Referenced(scene, rng);
  EXPECT_FALSE(check.Check(Frame(scene, rng, 0.01), "test", 0).moved_now);
  const ShiftCheck r = check.Check(Frame(scene, rng, 0.01, 2.0), "test", 1);
  EXPECT_TRUE(r.moved_now);
  EXPECT_NEAR(r.shift_x_px, 2.0, 0.2);
  EXPECT_TRUE(check.moved());
}

}  // namespace
}  // namespace umbra
