// umbrad's MQTT publisher (libmosquitto): event lines, retained per-camera
// state, the availability topic with its last will, Home Assistant discovery
// and, optionally, differential preview PNGs. Topics (docs/MONITORING.md):
//   PREFIX/available        "online" / "offline", retained; "offline" is also the last will
//   PREFIX/CAMERA/events    each events.jsonl line, byte-equal, at mqtt.qos, not retained
//   PREFIX/CAMERA/state     JSON (MonitorSink), retained when mqtt.retain_state
//   PREFIX/CAMERA/diff      the latest differential preview PNG (publish_maps), QoS 0
//   DISCOVERY/<component>/umbra_CAMERA/<object>/config   Home Assistant discovery, retained
//
// Delivery: event lines go through one queue per publisher, in order,
// bounded by mqtt.queue_max (when full the oldest line is dropped, counted
// and logged). A line leaves the queue only when libmosquitto reports it
// delivered (on_publish: PUBACK for QoS 1, PUBCOMP for QoS 2, sent for QoS 0);
// on a disconnect every unacknowledged line is sent again after the
// reconnect, in order, so a broker restart loses none and may duplicate some
// (at-least-once, as QoS 1 allows). At most kMaxInFlight lines are unacknowledged
// at once. State and discovery are "latest value" topics: not queued, sent
// again on every (re)connect. The network runs on libmosquitto's own thread
// (mosquitto_loop_start), which reconnects with back-off 1 s .. 30 s.
//
// Thread-safe: every method may be called from any thread (one mutex; the
// library's callbacks take it too). The password is read from
// mqtt.password_file and never logged.
#pragma once

#include <atomic>
#include <cstddef>
#include <deque>
#include <map>
#include <mutex>
#include <string>
#include <vector>

#include "daemon/config.h"

struct mosquitto;
struct mosquitto_message;

namespace umbra {

class MqttPublisher {
 public:
  static constexpr std::size_t kMaxInFlight = 64;  // unacknowledged event lines at once
  static constexpr double kShutdownDrainS = 5;     // the destructor waits this long for queued lines

  // Starts connecting (asynchronously: an unreachable broker is retried in
  // the background, never an error here). `cameras` are the camera names
  // discovery is published for. Throws std::runtime_error naming what failed
  // for set-up problems (unreadable password file, TLS files libmosquitto
  // refuses, no memory).
  MqttPublisher(const MqttConfig& config, const std::vector<std::string>& cameras);
  // Waits up to kShutdownDrainS for queued event lines, publishes "offline"
  // (retained), disconnects and stops the network thread.
  ~MqttPublisher();
  MqttPublisher(const MqttPublisher&) = delete;
  MqttPublisher& operator=(const MqttPublisher&) = delete;

  // Queues one event line (no newline) for PREFIX/CAMERA/events.
  void PublishEvent(const std::string& camera, const std::string& line);
  // The camera's latest state JSON; sent now if connected and after every reconnect.
  void PublishState(const std::string& camera, const std::string& json);
  // A PNG for PREFIX/CAMERA/diff; dropped when disconnected (the next one replaces it).
  void PublishDiff(const std::string& camera, const std::string& png);

  std::size_t queue_depth() const;  // event lines not yet acknowledged (including in flight)
  long dropped() const;             // event lines dropped because the queue was full
  long delivered() const;           // event lines acknowledged
  long connects() const;            // successful connections (the first and every reconnect)
  bool connected() const { return connected_.load(); }

  // The topics, for the sink and the tests.
  std::string AvailabilityTopic() const { return config_.topic_prefix + "/available"; }
  std::string CameraTopic(const std::string& camera, const char* leaf) const {
    return config_.topic_prefix + "/" + camera + "/" + leaf;
  }
  // The discovery messages for one camera: (topic, JSON payload).
  std::vector<std::pair<std::string, std::string>> DiscoveryMessages(const std::string& camera) const;

 private:
  struct Pending {
    std::string topic, payload;
    int mid = 0;  // libmosquitto's message id while in flight; 0 = not sent (since the last connect)
  };
  static void OnConnect(mosquitto*, void* self, int rc);
  static void OnDisconnect(mosquitto*, void* self, int rc);
  static void OnPublish(mosquitto*, void* self, int mid);
  void SendPendingLocked();  // requires mutex_: sends unsent lines up to kMaxInFlight
  void PublishRetainedLocked(const std::string& topic, const std::string& payload, bool retain);

  MqttConfig config_;
  std::vector<std::string> cameras_;
  mosquitto* mosq_ = nullptr;
  mutable std::mutex mutex_;
  std::deque<Pending> queue_;
  std::size_t in_flight_ = 0;
  std::map<std::string, std::string> state_;  // camera -> latest state JSON
  long dropped_ = 0, delivered_ = 0, connects_ = 0;
  std::atomic<bool> connected_{false};
  bool loop_started_ = false;
};

}  // namespace umbra
