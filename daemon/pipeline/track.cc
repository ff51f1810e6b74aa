#include "daemon/pipeline/track.h"

namespace umbra {

std::vector<TrackEvent> TrackStage::Update(long frame, double time_s, const std::vector<Blob>& blobs,
                                           bool occluder_events_allowed) {
  if (!occluder_events_allowed) return {};
  return tracker_.Update(frame, time_s, blobs);
}

DaemonEvent ToDaemonEvent(const TrackEvent& e, const std::string& camera, double wall_time_of_frame) {
  DaemonEvent d;
  d.type = e.type == TrackEvent::Type::kStart ? "start" : e.type == TrackEvent::Type::kUpdate ? "update" : "end";
  d.id = e.id;
  d.camera = camera;
  d.frame = e.frame;
  d.wall_time = wall_time_of_frame;
  d.monotonic_s = e.time_s;
  d.azimuth_deg = e.blob.azimuth_deg;
  d.elevation_deg = e.blob.elevation_deg;
  d.extent_deg = e.blob.extent_deg;
  d.sign = e.blob.sign;
  d.score = e.blob.score;
  d.scale_deg = e.blob.scale_deg;
  d.near = e.blob.near;
  d.distance_m = e.blob.distance_m;
  d.position_x_m = e.blob.x_m;
  d.position_y_m = e.blob.y_m;
  if (e.type == TrackEvent::Type::kEnd) {
    d.duration_s = e.duration_s;
    d.peak_score = e.peak_score;
    d.peak_azimuth_deg = e.peak_blob.azimuth_deg;
    d.peak_elevation_deg = e.peak_blob.elevation_deg;
  }
  return d;
}

}  // namespace umbra
