// Stage 7 of the per-frame walk (daemon/pipeline.h): blobs of the filtered
// map into events with start/update/end semantics and stable ids
// (estimator/detector.h EventTracker), and a tracker event as the line of
// the event log (DaemonEvent, daemon/outputs.h). While the camera is known
// to have moved (CameraMovedCheck) the map's directions are wrong: no
// occluder events are tracked. Not thread-safe.
#pragma once

#include <string>
#include <vector>

#include "daemon/outputs.h"
#include "estimator/detector.h"

namespace umbra {

class TrackStage {
 public:
  explicit TrackStage(const TrackerOptions& options) : tracker_(options) {}
  // The events of this frame; none (and the blobs ignored) when !occluder_events_allowed.
  std::vector<TrackEvent> Update(long frame, double time_s, const std::vector<Blob>& blobs,
                                 bool occluder_events_allowed);
  // kEnd for every open event (shutdown, camera lost, rebaseline, camera moved).
  std::vector<TrackEvent> EndAll(long frame, double time_s) { return tracker_.EndAll(frame, time_s); }
  bool active() const { return tracker_.active(); }  // an event is open

 private:
  EventTracker tracker_;
};

// The event log's line for a tracker event of `camera`; wall_time_of_frame:
// seconds since the Unix epoch of the frame it happened on.
DaemonEvent ToDaemonEvent(const TrackEvent& e, const std::string& camera, double wall_time_of_frame);

}  // namespace umbra
