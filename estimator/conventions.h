// umbra's shared conventions: the one place they are stated. Every module and
// file format follows them; tests/estimator/conventions_test.cc pins them.
//
// World frame   right-handed, Z up, metres.
// Camera        OpenCV pinhole. Intrinsics fx fy cx cy in pixels of the
//               camera's native resolution; pixel (u, v) has its centre at
//               integer coordinates. Extrinsics are world-to-camera
//               (camera_from_world): point_in_camera = R * point_in_world + t,
//               camera axes x right, y down, z forward (what cv::solvePnP
//               returns). Distortion (k1 k2 p1 p2 [k3 ...]) is removed from
//               frames before they reach the model (io/ undistorts with the
//               same K), so the transport uses the pinhole model only.
// Model image   the frame area-averaged to model.width x model.height; the
//               intrinsics are rescaled with it (CameraModel::Rescaled).
//               Pixels are indexed row-major: index = v * width + u.
// Env map       equirectangular H x W (default 32 x 64). Row 0 is the zenith
//               (+Z), row H-1 the nadir. Texel (i, j) spans polar angle
//               theta in [i pi/H, (i+1) pi/H] and azimuth phi in
//               [j 2pi/W, (j+1) 2pi/W], phi from +X towards +Y
//               (counter-clockwise seen from above). Direction
//               d = (sin th cos ph, sin th sin ph, cos th). Texel index is
//               i * W + j. Solid angle (2pi/W)(cos th0 - cos th1), exact.
// Radiometry    linear values only; the env map's unit is "radiance that
//               produces this image value". Lambertian surfaces with albedo
//               rho in [0, 1]. A direct transport entry is the pixel-footprint
//               average of rho/pi * integral_texel V(p, w) max(0, n.w) dw.
// Textures      UV (0,0) is the bottom-left of the texture image, (1,1) the
//               top-right (OBJ convention): row = (1 - v) * rows.
// Signs         differential maps: negative = light blocked since the
//               reference (an occluder arrived), positive = light revealed.
// Colour        a monochrome camera sees the Rec. 709 luminance of linear
//               RGB (Luminance below); colour maps and frames are reduced to
//               one grey value the same way.
#pragma once

namespace umbra {

// Bumped whenever a convention above changes; written into every model file
// and output EXR header so that files made under other rules are refused.
inline constexpr int kConventionsVersion = 1;

inline constexpr double kPi = 3.14159265358979323846;

// Rec. 709 luminance weights of linear R, G, B.
inline constexpr double kLuminanceR = 0.2126, kLuminanceG = 0.7152, kLuminanceB = 0.0722;

// Rec. 709 luminance of linear r, g, b, in their own scalar type.
template <typename T>
constexpr T Luminance(T r, T g, T b) {
  return static_cast<T>(kLuminanceR) * r + static_cast<T>(kLuminanceG) * g + static_cast<T>(kLuminanceB) * b;
}

}  // namespace umbra
