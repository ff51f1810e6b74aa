#include "daemon/mqtt.h"

#include <mosquitto.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <fstream>
#include <stdexcept>
#include <thread>

#include <spdlog/spdlog.h>

#include "daemon/logging.h"
#include "daemon/outputs.h"

namespace umbra {
namespace {

std::shared_ptr<spdlog::logger> Log() { return DaemonLogger(); }

constexpr int kKeepaliveS = 30;
constexpr const char* kOnline = "online";
constexpr const char* kOffline = "offline";

// libmosquitto's global state: initialised once per process, never cleaned
// up (mosquitto_lib_cleanup while another publisher lives would break it).
void InitLibraryOnce() {
  static const int rc = mosquitto_lib_init();
  if (rc != MOSQ_ERR_SUCCESS) throw std::runtime_error(std::string("mqtt: mosquitto_lib_init: ") + mosquitto_strerror(rc));
}

std::string ReadPassword(const std::string& path) {
  std::ifstream in(path);
  std::string line;
  if (!in || !std::getline(in, line)) throw std::runtime_error("mqtt: cannot read the password file '" + path + "'");
  if (!line.empty() && line.back() == '\r') line.pop_back();
  return line;
}

// One Home Assistant discovery config object.
std::string DiscoveryJson(const std::string& name, const std::string& unique_id, const std::string& state_topic,
                          const std::string& value_template, const std::string& availability_topic,
                          const std::string& camera, const std::string& extra) {
  std::string json = "{";
  json += "\"name\":" + JsonString(name);
  json += ",\"unique_id\":" + JsonString(unique_id);
  json += ",\"object_id\":" + JsonString(unique_id);
  json += ",\"state_topic\":" + JsonString(state_topic);
  json += ",\"value_template\":" + JsonString(value_template);
  json += ",\"availability_topic\":" + JsonString(availability_topic);
  json += ",\"payload_available\":\"online\",\"payload_not_available\":\"offline\"";
  json += extra;
  json += ",\"device\":{\"identifiers\":[" + JsonString("umbra_" + camera) + "],\"name\":" +
          JsonString("umbra " + camera) + ",\"manufacturer\":\"umbra\",\"model\":\"umbrad\"}";
  return json + "}";
}

}  // namespace

MqttPublisher::MqttPublisher(const MqttConfig& config, const std::vector<std::string>& cameras)
    : config_(config), cameras_(cameras) {
  InitLibraryOnce();
  mosq_ = mosquitto_new(config_.client_id.c_str(), /*clean_session=*/true, this);
  if (!mosq_) throw std::runtime_error("mqtt: mosquitto_new failed (out of memory or a bad client id '" + config_.client_id + "')");
  auto fail = [&](const std::string& what, int rc) {
    mosquitto_destroy(mosq_);
    mosq_ = nullptr;
    throw std::runtime_error("mqtt: " + what + ": " + mosquitto_strerror(rc));
  };
  mosquitto_int_option(mosq_, MOSQ_OPT_PROTOCOL_VERSION, MQTT_PROTOCOL_V311);
  if (!config_.username.empty()) {
    const std::string password = config_.password_file.empty() ? std::string() : ReadPassword(config_.password_file);
    const int rc = mosquitto_username_pw_set(mosq_, config_.username.c_str(),
                                             config_.password_file.empty() ? nullptr : password.c_str());
    if (rc != MOSQ_ERR_SUCCESS) fail("username/password", rc);
  }
  if (!config_.tls_ca_file.empty()) {
    const int rc = mosquitto_tls_set(mosq_, config_.tls_ca_file.c_str(), nullptr,
                                     config_.tls_cert_file.empty() ? nullptr : config_.tls_cert_file.c_str(),
                                     config_.tls_key_file.empty() ? nullptr : config_.tls_key_file.c_str(), nullptr);
    if (rc != MOSQ_ERR_SUCCESS) fail("TLS set-up with '" + config_.tls_ca_file + "'", rc);
  }
  const std::string will = AvailabilityTopic();
  int rc = mosquitto_will_set(mosq_, will.c_str(), static_cast<int>(std::char_traits<char>::length(kOffline)), kOffline,
                              1, /*retain=*/true);
  if (rc != MOSQ_ERR_SUCCESS) fail("last will", rc);
  mosquitto_connect_callback_set(mosq_, &MqttPublisher::OnConnect);
  mosquitto_disconnect_callback_set(mosq_, &MqttPublisher::OnDisconnect);
  mosquitto_publish_callback_set(mosq_, &MqttPublisher::OnPublish);
  mosquitto_reconnect_delay_set(mosq_, 1, 30, /*exponential=*/true);
  // The loop thread first, then the connection: started this way, libmosquitto
  // makes the first attempt on its thread and keeps retrying with the back-off
  // when the broker is not up yet (an attempt that failed before the loop
  // started is never retried).
  rc = mosquitto_loop_start(mosq_);
  if (rc != MOSQ_ERR_SUCCESS) fail("mosquitto_loop_start", rc);
  loop_started_ = true;
  rc = mosquitto_connect_async(mosq_, config_.host.c_str(), config_.port, kKeepaliveS);
  if (rc != MOSQ_ERR_SUCCESS)
    Log()->warn("mqtt: cannot connect to {}:{} yet ({}); retrying in the background", config_.host, config_.port,
                rc == MOSQ_ERR_ERRNO ? std::strerror(errno) : mosquitto_strerror(rc));
  Log()->info("mqtt: publishing to {}:{} under '{}'{}", config_.host, config_.port, config_.topic_prefix,
              config_.discovery_prefix.empty() ? "" : " with Home Assistant discovery under '" + config_.discovery_prefix + "'");
}

MqttPublisher::~MqttPublisher() {
  if (!mosq_) return;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(kShutdownDrainS);
  while (std::chrono::steady_clock::now() < deadline && queue_depth() > 0)
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!queue_.empty())
      Log()->warn("mqtt: stopping with {} event line(s) not acknowledged by the broker", queue_.size());
    if (connected_) {
      int mid = 0;
      mosquitto_publish(mosq_, &mid, AvailabilityTopic().c_str(), static_cast<int>(std::char_traits<char>::length(kOffline)),
                        kOffline, 1, true);
    }
  }
  // Give the "offline" message a moment to reach the broker before the disconnect.
  const auto offline_deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(500);
  while (connected_ && std::chrono::steady_clock::now() < offline_deadline && mosquitto_want_write(mosq_))
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  mosquitto_disconnect(mosq_);
  if (loop_started_) mosquitto_loop_stop(mosq_, /*force=*/false);
  mosquitto_destroy(mosq_);
}

void MqttPublisher::PublishEvent(const std::string& camera, const std::string& line) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (queue_.size() >= static_cast<std::size_t>(config_.queue_max)) {
    // Drop the oldest line that is not in flight (an in-flight one may still be acknowledged).
    auto victim = queue_.begin();
    while (victim != queue_.end() && victim->mid != 0) ++victim;
    if (victim == queue_.end()) victim = queue_.begin();
    if (victim->mid > 0) --in_flight_;
    queue_.erase(victim);
    ++dropped_;
    if (dropped_ == 1 || dropped_ % 1000 == 0)
      Log()->error("mqtt: the event queue is full ({} lines): dropped {} line(s) so far", config_.queue_max, dropped_);
  }
  queue_.push_back(Pending{CameraTopic(camera, "events"), line, 0});
  if (connected_) SendPendingLocked();
}

void MqttPublisher::PublishState(const std::string& camera, const std::string& json) {
  std::lock_guard<std::mutex> lock(mutex_);
  state_[camera] = json;
  if (connected_) PublishRetainedLocked(CameraTopic(camera, "state"), json, config_.retain_state);
}

void MqttPublisher::PublishDiff(const std::string& camera, const std::string& png) {
  if (!connected_) return;
  std::lock_guard<std::mutex> lock(mutex_);
  mosquitto_publish(mosq_, nullptr, CameraTopic(camera, "diff").c_str(), static_cast<int>(png.size()), png.data(), 0,
                    false);
}

std::size_t MqttPublisher::queue_depth() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return queue_.size();
}

long MqttPublisher::dropped() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return dropped_;
}

long MqttPublisher::delivered() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return delivered_;
}

long MqttPublisher::connects() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return connects_;
}

std::vector<std::pair<std::string, std::string>> MqttPublisher::DiscoveryMessages(const std::string& camera) const {
  std::vector<std::pair<std::string, std::string>> out;
  if (config_.discovery_prefix.empty()) return out;
  const std::string node = "umbra_" + camera;
  const std::string state = CameraTopic(camera, "state");
  const std::string available = AvailabilityTopic();
  auto topic = [&](const char* component, const char* object) {
    return config_.discovery_prefix + "/" + component + "/" + node + "/" + object + "/config";
  };
  out.emplace_back(topic("binary_sensor", "occluder"),
                   DiscoveryJson("umbra " + camera + " occluder", node + "_occluder", state,
                                 "{{ 'ON' if value_json.occluder_present else 'OFF' }}", available, camera,
                                 ",\"device_class\":\"occupancy\",\"payload_on\":\"ON\",\"payload_off\":\"OFF\""));
  out.emplace_back(topic("sensor", "azimuth"),
                   DiscoveryJson("umbra " + camera + " azimuth", node + "_azimuth", state,
                                 "{{ value_json.latest_azimuth_deg }}", available, camera,
                                 ",\"unit_of_measurement\":\"\xc2\xb0\",\"icon\":\"mdi:compass\""));
  out.emplace_back(topic("sensor", "event_rate"),
                   DiscoveryJson("umbra " + camera + " event rate", node + "_event_rate", state,
                                 "{{ value_json.events_per_hour }}", available, camera,
                                 ",\"unit_of_measurement\":\"events/h\",\"state_class\":\"measurement\""));
  return out;
}

void MqttPublisher::PublishRetainedLocked(const std::string& topic, const std::string& payload, bool retain) {
  const int rc = mosquitto_publish(mosq_, nullptr, topic.c_str(), static_cast<int>(payload.size()), payload.data(), 1,
                                   retain);
  if (rc != MOSQ_ERR_SUCCESS) Log()->debug("mqtt: publish to '{}' failed: {}", topic, mosquitto_strerror(rc));
}

void MqttPublisher::SendPendingLocked() {
  for (Pending& p : queue_) {
    if (in_flight_ >= kMaxInFlight) break;
    if (p.mid != 0) continue;
    int mid = 0;
    const int rc = mosquitto_publish(mosq_, &mid, p.topic.c_str(), static_cast<int>(p.payload.size()),
                                     p.payload.data(), config_.qos, false);
    if (rc != MOSQ_ERR_SUCCESS) {
      // Not connected after all (the disconnect callback is on its way): sent again on the reconnect.
      Log()->debug("mqtt: publish failed: {}", mosquitto_strerror(rc));
      break;
    }
    p.mid = mid;
    ++in_flight_;
  }
}

void MqttPublisher::OnConnect(mosquitto*, void* self_ptr, int rc) {
  auto* self = static_cast<MqttPublisher*>(self_ptr);
  if (rc != 0) {
    Log()->warn("mqtt: the broker {}:{} refused the connection: {}", self->config_.host, self->config_.port,
                mosquitto_connack_string(rc));
    return;
  }
  std::lock_guard<std::mutex> lock(self->mutex_);
  ++self->connects_;
  Log()->info("mqtt: connected to {}:{}{}", self->config_.host, self->config_.port,
              self->queue_.empty() ? std::string() : fmt::format("; sending {} queued event line(s)", self->queue_.size()));
  self->connected_ = true;
  self->PublishRetainedLocked(self->AvailabilityTopic(), kOnline, true);
  for (const std::string& camera : self->cameras_)
    for (const auto& [topic, payload] : self->DiscoveryMessages(camera)) self->PublishRetainedLocked(topic, payload, true);
  for (const auto& [camera, json] : self->state_)
    self->PublishRetainedLocked(self->CameraTopic(camera, "state"), json, self->config_.retain_state);
  // Lines in flight at the disconnect were reset there: all go out again, in order.
  self->SendPendingLocked();
}

void MqttPublisher::OnDisconnect(mosquitto*, void* self_ptr, int rc) {
  auto* self = static_cast<MqttPublisher*>(self_ptr);
  std::lock_guard<std::mutex> lock(self->mutex_);
  self->connected_ = false;
  // Unacknowledged lines are sent again after the reconnect (a duplicate at worst).
  for (Pending& p : self->queue_)
    if (p.mid > 0) p.mid = 0;
  self->in_flight_ = 0;
  if (rc != 0)
    Log()->warn("mqtt: lost the connection to {}:{} ({}); {} event line(s) queued, reconnecting", self->config_.host,
                self->config_.port, mosquitto_strerror(rc), self->queue_.size());
}

void MqttPublisher::OnPublish(mosquitto*, void* self_ptr, int mid) {
  auto* self = static_cast<MqttPublisher*>(self_ptr);
  std::lock_guard<std::mutex> lock(self->mutex_);
  bool acked = false;
  for (Pending& p : self->queue_)
    if (p.mid == mid) {
      p.mid = -1;  // acknowledged; removed once every line before it is
      acked = true;
      break;
    }
  if (!acked) return;  // a state/discovery message, or a line sent before a reconnect
  --self->in_flight_;
  while (!self->queue_.empty() && self->queue_.front().mid == -1) {
    self->queue_.pop_front();
    ++self->delivered_;
  }
  if (self->connected_) self->SendPendingLocked();
}

}  // namespace umbra
