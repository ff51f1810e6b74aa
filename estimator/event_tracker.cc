// EventTracker and TrackerOptions (declared in estimator/detector.h): blobs
// of consecutive maps into events with new/update/end semantics.
#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <tuple>
#include <vector>

#include <spdlog/fmt/fmt.h>

#include "estimator/detector.h"
#include "estimator/options_check.h"

namespace umbra {

using internal::ThrowIfBad;

const char* TrackEventTypeName(TrackEvent::Type type) {
  switch (type) {
    case TrackEvent::Type::kStart: return "start";
    case TrackEvent::Type::kUpdate: return "update";
    case TrackEvent::Type::kEnd: return "end";
  }
  return "unknown";
}

std::vector<std::string> TrackerOptions::Check() const {
  std::vector<std::string> errors;
  if (min_frames < 1) errors.push_back(fmt::format("min_frames must be >= 1 (is {})", min_frames));
  if (event_gap < 1) errors.push_back(fmt::format("event_gap must be >= 1 (is {})", event_gap));
  if (!(std::isfinite(near_gate_m) && near_gate_m > 0))
    errors.push_back(fmt::format("near_gate_m must be a positive number of metres (is {})", near_gate_m));
  if (!(std::isfinite(gate_deg) && gate_deg > 0))
    errors.push_back(fmt::format("gate_deg must be a positive number of degrees (is {})", gate_deg));
  return errors;
}

EventTracker::EventTracker(TrackerOptions options, long first_id) : options_(options), next_id_(first_id) {
  ThrowIfBad("EventTracker options", options_.Check());
}

bool EventTracker::active() const {
  return std::any_of(tracks_.begin(), tracks_.end(), [](const Track& t) { return t.started; });
}

long EventTracker::next_id() const { return next_id_; }

int EventTracker::open_events() const {
  return static_cast<int>(std::count_if(tracks_.begin(), tracks_.end(), [](const Track& t) { return t.started; }));
}

int EventTracker::candidates() const { return static_cast<int>(tracks_.size()) - open_events(); }

double EventTracker::SafeTime(double time_s) {
  if (std::isfinite(time_s)) last_time_ = time_s;
  return last_time_;
}

TrackEvent EventTracker::MakeEvent(const Track& track, TrackEvent::Type type, long frame, double time_s) const {
  TrackEvent e;
  e.type = type;
  e.id = track.id;
  e.blob = track.last;
  e.frame = frame;
  e.time_s = time_s;
  e.start_frame = track.start_frame;
  e.start_time_s = track.start_time;
  e.last_frame = track.last_frame;
  e.duration_s = (type == TrackEvent::Type::kEnd ? track.last_time : time_s) - track.start_time;
  e.peak_score = track.peak_score;
  e.peak_blob = track.peak_blob;
  return e;
}

std::vector<TrackEvent> EventTracker::Update(long frame, double time_s, const std::vector<Blob>& blobs) {
  time_s = SafeTime(time_s);
  std::vector<int> usable;
  for (int b = 0; b < static_cast<int>(blobs.size()); ++b) {
    const Blob& blob = blobs[b];
    if ((blob.sign == 1 || blob.sign == -1) && std::isfinite(blob.azimuth_deg) && std::isfinite(blob.elevation_deg))
      usable.push_back(b);
  }

  // Greedy assignment over all gated (track, blob) pairs, nearest first.
  struct Pair {
    double distance;
    long order;
    int track, blob;
  };
  std::vector<Pair> pairs;
  for (int t = 0; t < static_cast<int>(tracks_.size()); ++t)
    for (int b : usable) {
      const Track& track = tracks_[t];
      if (blobs[b].sign != track.sign) continue;
      double d = AngularDistanceDeg(track.last.azimuth_deg, track.last.elevation_deg, blobs[b].azimuth_deg,
                                    blobs[b].elevation_deg);
      if (track.last.near && blobs[b].near) {
        // On the ground: a move of near_gate_m counts as one of gate_deg.
        const double m = std::hypot(track.last.x_m - blobs[b].x_m, track.last.y_m - blobs[b].y_m);
        if (m <= options_.near_gate_m) d = std::min(d, m / options_.near_gate_m * options_.gate_deg);
      }
      if (d <= options_.gate_deg) pairs.push_back({d, track.order, t, b});
    }
  std::sort(pairs.begin(), pairs.end(), [](const Pair& a, const Pair& b) {
    return std::tie(a.distance, a.order, a.blob) < std::tie(b.distance, b.order, b.blob);
  });
  std::vector<int> match(tracks_.size(), -1);
  std::vector<char> blob_used(blobs.size(), 0);
  for (const Pair& p : pairs) {
    if (match[p.track] >= 0 || blob_used[p.blob]) continue;
    match[p.track] = p.blob;
    blob_used[p.blob] = 1;
  }

  std::vector<TrackEvent> ends, updates, starts;
  std::vector<Track> kept;
  auto observe = [&](Track* track, const Blob& blob) {
    track->last = blob;
    track->last_frame = frame;
    track->last_time = time_s;
    ++track->hits;
    track->misses = 0;
    if (blob.score > track->peak_score || track->hits == 1) {
      track->peak_score = blob.score;
      track->peak_blob = blob;
    }
  };
  auto promote = [&](Track* track) {
    if (track->started || track->hits < options_.min_frames) return false;
    track->started = true;
    track->id = next_id_++;
    return true;
  };
  for (int t = 0; t < static_cast<int>(tracks_.size()); ++t) {
    Track track = tracks_[t];
    if (match[t] >= 0) {
      observe(&track, blobs[match[t]]);
      if (track.started)
        updates.push_back(MakeEvent(track, TrackEvent::Type::kUpdate, frame, time_s));
      else if (promote(&track))
        starts.push_back(MakeEvent(track, TrackEvent::Type::kStart, frame, time_s));
      kept.push_back(track);
      continue;
    }
    if (!track.started) continue;  // a candidate needs consecutive frames
    if (++track.misses >= options_.event_gap) {
      ends.push_back(MakeEvent(track, TrackEvent::Type::kEnd, frame, time_s));
      continue;
    }
    kept.push_back(track);
  }
  for (int b : usable) {
    if (blob_used[b]) continue;
    Track track;
    track.sign = blobs[b].sign;
    track.start_frame = frame;
    track.start_time = time_s;
    track.order = next_order_++;
    observe(&track, blobs[b]);
    if (promote(&track)) starts.push_back(MakeEvent(track, TrackEvent::Type::kStart, frame, time_s));
    kept.push_back(track);
  }
  tracks_ = std::move(kept);

  auto by_id = [](const TrackEvent& a, const TrackEvent& b) { return a.id < b.id; };
  std::sort(ends.begin(), ends.end(), by_id);
  std::sort(updates.begin(), updates.end(), by_id);
  std::sort(starts.begin(), starts.end(), by_id);
  std::vector<TrackEvent> events = std::move(ends);
  events.insert(events.end(), updates.begin(), updates.end());
  events.insert(events.end(), starts.begin(), starts.end());
  return events;
}

std::vector<TrackEvent> EventTracker::EndAll(long frame, double time_s) {
  time_s = SafeTime(time_s);
  std::vector<TrackEvent> events;
  for (const Track& track : tracks_)
    if (track.started) events.push_back(MakeEvent(track, TrackEvent::Type::kEnd, frame, time_s));
  std::sort(events.begin(), events.end(), [](const TrackEvent& a, const TrackEvent& b) { return a.id < b.id; });
  tracks_.clear();
  return events;
}

}  // namespace umbra
