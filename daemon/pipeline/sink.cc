#include "daemon/pipeline/sink.h"

namespace umbra {

const char* CameraStateName(CameraState state) {
  switch (state) {
    case CameraState::kReferencing: return "referencing";
    case CameraState::kRunning: return "running";
    case CameraState::kCameraLost: return "camera_lost";
    case CameraState::kCameraMoved: return "camera_moved";
    case CameraState::kStopped: return "stopped";
  }
  return "running";
}

}  // namespace umbra
