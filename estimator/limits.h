// The stated maxima of every input umbra reads: one place, so that the
// loaders, the checks and docs/ROBUSTNESS.md agree. Each is checked before
// the work it bounds (file sizes before reading, image dimensions from the
// header before decoding, counts before anything is sized by them) and a
// value beyond it is refused with an error naming the file and key.
// Constants only; thread-safe.
#pragma once

#include <cstdint>

namespace umbra::limits {

// --- Geometry (metres). Embree traces float rays: at 1e5 m a float still
// resolves 8 mm, and ray origins, directions and hit distances stay far from
// the range where its ray.valid() assertion fires (about 1.8e19). Every scene
// coordinate (camera centre, object placement, plane size, mesh extent) is
// bounded by it.
inline constexpr double kMaxSceneCoordinateM = 1e5;

// --- Camera intrinsics (pixels of the native image).
inline constexpr double kMaxFocalPx = 1e6;  // fx, fy in (0, 1e6)
// cx, cy within this many image widths (heights) of the image centre.
inline constexpr double kMaxPrincipalPointOffsetImages = 4;
// |each OpenCV distortion coefficient|.
inline constexpr double kMaxDistortionCoefficient = 100;

// --- Images.
// Width and height of any image file umbra decodes (frames, textures,
// environment maps), read from the file header before decoding.
inline constexpr int kMaxImageSidePx = 16384;
// Model image and native camera width/height.
inline constexpr int kMaxCameraSidePx = 16384;

// Largest |linear value| a model-resolution frame pixel may hold (integer
// encodings give [0, 1]; HDR EXR frames a few hundred at most).
inline constexpr double kMaxFrameValue = 1e6;

// --- Environment grid (texels) of a model.
inline constexpr int kMaxEnvHeight = 1024;
inline constexpr int kMaxEnvWidth = 2048;
// env texels x model pixels: bounds the dense transport A (float32, 4 bytes
// each) a build allocates: 2^31 entries = 8 GiB per channel.
inline constexpr std::int64_t kMaxTransportEntries = std::int64_t{1} << 31;

// --- Files.
// YAML files (scene, recording.yaml, sequence specs, daemon configuration):
// refused above this size, and refused if not a regular file.
inline constexpr std::int64_t kMaxYamlFileBytes = 16 << 20;
// Mesh files (OBJ, PLY, bunny.js), read whole before parsing.
inline constexpr std::int64_t kMaxMeshFileBytes = std::int64_t{1} << 30;

// --- Recordings.
inline constexpr long long kMaxRecordingFrames = 10000000;  // `count`
inline constexpr double kMinFps = 1e-3;
inline constexpr double kMaxFps = 1e4;

}  // namespace umbra::limits
