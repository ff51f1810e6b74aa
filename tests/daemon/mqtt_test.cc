// umbrad's MQTT output against a real broker: a mosquitto started on a free
// loopback port, umbrad replaying recordings/demo/walk, and a libmosquitto
// subscriber on PREFIX/# in this process. Also the `mqtt:` configuration's
// errors. mosquitto missing: a failure with CI set, else a skip.
#include <mosquitto.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <atomic>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "daemon/config.h"
#include "daemon/mqtt.h"
#include "tests/daemon/monitoring_test_support.h"

namespace umbra {
namespace {

namespace fs = std::filesystem;
using testing::ReadText;

constexpr const char* kPrefix = "umbratest";

std::vector<std::string> Lines(const std::string& text) {
  std::vector<std::string> lines;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line))
    if (!line.empty()) lines.push_back(line);
  return lines;
}

// A broker on 127.0.0.1:port with persistence (so the test subscriber's
// session, and the messages queued for it, survive a broker restart).
class Broker {
 public:
  Broker(std::string binary, fs::path dir, int port) : binary_(std::move(binary)), dir_(std::move(dir)), port_(port) {
    fs::create_directories(dir_ / "db");
    // Started as root, mosquitto drops to its own user, which must be able to save the database.
    fs::permissions(dir_ / "db", fs::perms::all);
    std::ofstream(dir_ / "mosquitto.conf") << "listener " << port_ << " 127.0.0.1\nallow_anonymous true\n"
                                           << "persistence true\npersistence_location " << (dir_ / "db").string()
                                           << "/\nlog_dest stdout\n";
  }
  ~Broker() { Stop(); }
  bool Start() {
    pid_ = testing::SpawnProcess({binary_, "-c", (dir_ / "mosquitto.conf").string()}, dir_ / "broker.log");
    // Listening once a client can connect.
    return pid_ > 0 && testing::WaitFor([&] { return Reachable(); }, 10);
  }
  void Stop() {
    testing::StopProcess(pid_);
    pid_ = -1;
  }
  std::string log() const { return ReadText(dir_ / "broker.log"); }

 private:
  bool Reachable() const {
    const int fd = socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    addr.sin_port = htons(static_cast<uint16_t>(port_));
    const bool ok = connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) == 0;
    close(fd);
    return ok;
  }
  std::string binary_;
  fs::path dir_;
  int port_;
  pid_t pid_ = -1;
};

struct Message {
  std::string topic, payload;
  bool retained = false;
};

// A QoS 1 subscriber on PREFIX/# that records every message. With a fixed id
// and clean_session false its subscription outlives a broker restart.
class Subscriber {
 public:
  Subscriber(int port, const std::string& id, bool persistent) {
    mosquitto_lib_init();
    mosq_ = mosquitto_new(id.c_str(), !persistent, this);
    mosquitto_connect_callback_set(mosq_, [](mosquitto* m, void*, int rc) {
      if (rc == 0) mosquitto_subscribe(m, nullptr, "#", 1);
    });
    mosquitto_message_callback_set(mosq_, [](mosquitto*, void* self, const mosquitto_message* msg) {
      auto* s = static_cast<Subscriber*>(self);
      std::lock_guard<std::mutex> lock(s->mutex_);
      s->messages_.push_back(
          Message{msg->topic, std::string(static_cast<const char*>(msg->payload), msg->payloadlen), msg->retain});
    });
    mosquitto_subscribe_callback_set(mosq_, [](mosquitto*, void* self, int, int, const int*) {
      static_cast<Subscriber*>(self)->subscribed_ = true;
    });
    mosquitto_reconnect_delay_set(mosq_, 1, 1, false);
    mosquitto_connect(mosq_, "127.0.0.1", port, 30);
    mosquitto_loop_start(mosq_);
  }
  ~Subscriber() {
    mosquitto_disconnect(mosq_);
    mosquitto_loop_stop(mosq_, false);
    mosquitto_destroy(mosq_);
  }
  std::vector<Message> messages() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return messages_;
  }
  // The broker confirmed the subscription (at least once).
  bool WaitSubscribed(double seconds) const {
    return testing::WaitFor([&] { return subscribed_.load(); }, seconds);
  }
  std::vector<std::string> Payloads(const std::string& topic) const {
    std::vector<std::string> out;
    for (const Message& m : messages())
      if (m.topic == topic) out.push_back(m.payload);
    return out;
  }

 private:
  mosquitto* mosq_ = nullptr;
  std::atomic<bool> subscribed_{false};
  mutable std::mutex mutex_;
  std::vector<Message> messages_;
};

// The received event lines with QoS 1 redeliveries removed: a line is
// dropped when it equals one already received (every log line is distinct:
// each names its frame, type and id). What remains must be the log, in order.
std::vector<std::string> WithoutRedeliveries(const std::vector<std::string>& received) {
  std::vector<std::string> out;
  std::set<std::string> seen;
  for (const std::string& line : received)
    if (seen.insert(line).second) out.push_back(line);
  return out;
}

class MqttUmbrad : public ::testing::Test {
 protected:
  void SetUp() override {
    UMBRA_REQUIRE_ASSET(bunny, "bunny.ply");
    model_ = testing::DemoModel();
    ASSERT_FALSE(model_.empty()) << "building the demo model failed";
    dir_ = testing::ScratchDir("mqtt");
    port_ = testing::FreePort();
    ASSERT_GT(port_, 0);
  }
  // umbrad replaying the walk in real time at `fps` with MQTT (and discovery) on port_.
  fs::path WriteConfig(double fps, bool publish_maps = false) {
    const fs::path config = dir_ / "umbrad.yaml";
    std::ofstream(config) << "state_dir: " << (dir_ / "state").string() << "\n"
                          << "mqtt: {host: 127.0.0.1, port: " << port_ << ", client_id: umbrad-test, topic_prefix: "
                          << kPrefix << ", qos: 1, discovery_prefix: hatest, publish_maps: " << (publish_maps ? "true" : "false")
                          << "}\n"
                          << "defaults:\n  model: " << model_.string() << "\n  realtime: true\n  fps: " << fps
                          << "\n  status: {interval_s: 0.5}\n"
                          << "cameras:\n  - name: demo\n    source: " << testing::DemoRecording("walk").string() << "\n";
    return config;
  }
  fs::path EventsFile() const { return dir_ / "state" / "demo" / "events.jsonl"; }
  std::string UmbradLog() const { return ReadText(dir_ / "umbrad.log"); }

  fs::path model_, dir_;
  int port_ = 0;
};

TEST_F(MqttUmbrad, EveryEventLineStateAvailabilityAndDiscoveryArrive) {
  UMBRA_REQUIRE_PROGRAM(mosquitto, "mosquitto");
  Broker broker(mosquitto, dir_ / "broker", port_);
  ASSERT_TRUE(broker.Start()) << broker.log();
  Subscriber live(port_, "umbra-test-live", false);
  ASSERT_TRUE(live.WaitSubscribed(10));
  const auto started = std::chrono::steady_clock::now();
  const pid_t pid = testing::SpawnProcess(
      {testing::UmbradBinary().string(), "--config", WriteConfig(0, /*publish_maps=*/true).string()}, dir_ / "umbrad.log");
  ASSERT_GT(pid, 0);
  const int rc = testing::WaitExit(pid, 300);
  const double run_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  ASSERT_EQ(rc, 0) << UmbradLog();
  const std::string available = std::string(kPrefix) + "/available";
  ASSERT_TRUE(testing::WaitFor(
      [&] {
        const auto a = live.Payloads(available);
        return !a.empty() && a.back() == "offline";
      },
      10))
      << "no 'offline' after umbrad exited";

  // Every events.jsonl line, byte-equal, in order (a clean run: no redeliveries expected either).
  const std::vector<std::string> logged = Lines(ReadText(EventsFile()));
  ASSERT_GE(logged.size(), 3u) << UmbradLog();
  const std::vector<std::string> received = live.Payloads(std::string(kPrefix) + "/demo/events");
  EXPECT_EQ(WithoutRedeliveries(received), logged);

  const std::vector<std::string> availability = live.Payloads(available);
  ASSERT_GE(availability.size(), 2u);
  EXPECT_NE(std::find(availability.begin(), availability.end(), "online"), availability.end());
  EXPECT_EQ(availability.back(), "offline");

  // publish_maps: differential preview PNGs, at most one a second.
  const std::vector<std::string> diffs = live.Payloads(std::string(kPrefix) + "/demo/diff");
  ASSERT_GE(diffs.size(), 1u);
  EXPECT_LE(static_cast<double>(diffs.size()), run_s + 1) << "more than one map a second";
  for (const std::string& png : diffs) EXPECT_EQ(png.substr(0, 8), std::string("\x89PNG\r\n\x1a\n", 8));

  // A fresh subscriber gets the retained messages: availability, state and discovery.
  Subscriber late(port_, "umbra-test-late", false);
  ASSERT_TRUE(testing::WaitFor([&] { return late.messages().size() >= 5; }, 10));
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  std::map<std::string, Message> retained;
  for (const Message& m : late.messages())
    if (m.retained) retained[m.topic] = m;
  ASSERT_TRUE(retained.count(available));
  EXPECT_EQ(retained[available].payload, "offline");
  const std::string state_topic = std::string(kPrefix) + "/demo/state";
  ASSERT_TRUE(retained.count(state_topic)) << "no retained state";
  const YAML::Node state = YAML::Load(retained[state_topic].payload);
  EXPECT_EQ(state["camera"].as<std::string>(), "demo");
  EXPECT_EQ(state["state"].as<std::string>(), "stopped");
  EXPECT_FALSE(state["occluder_present"].as<bool>()) << "every event ended at the end of the recording";
  EXPECT_TRUE(state["open_events"].IsSequence());
  EXPECT_GT(state["noise_sigma"].as<double>(), 0);
  EXPECT_TRUE(state["last_frame_time"].IsScalar());
  EXPECT_GE(state["events_per_hour"].as<int>(), 1);
  EXPECT_TRUE(state["latest_azimuth_deg"].IsScalar());
  EXPECT_TRUE(state["fps"].IsScalar());

  const std::vector<std::string> discovery = {"hatest/binary_sensor/umbra_demo/occluder/config",
                                              "hatest/sensor/umbra_demo/azimuth/config",
                                              "hatest/sensor/umbra_demo/event_rate/config"};
  for (const std::string& topic : discovery) {
    ASSERT_TRUE(retained.count(topic)) << "no retained discovery config on " << topic;
    const YAML::Node config = YAML::Load(retained[topic].payload);
    ASSERT_TRUE(config.IsMap()) << retained[topic].payload;
    EXPECT_EQ(config["state_topic"].as<std::string>(), state_topic);
    EXPECT_EQ(config["availability_topic"].as<std::string>(), available);
    EXPECT_EQ(config["payload_available"].as<std::string>(), "online");
    EXPECT_EQ(config["payload_not_available"].as<std::string>(), "offline");
    EXPECT_FALSE(config["unique_id"].as<std::string>().empty());
    EXPECT_TRUE(config["value_template"].IsScalar());
    ASSERT_TRUE(config["device"].IsMap());
    EXPECT_EQ(config["device"]["identifiers"][0].as<std::string>(), "umbra_demo");
  }
  EXPECT_EQ(YAML::Load(retained[discovery[0]].payload)["device_class"].as<std::string>(), "occupancy");
  // status.json reports the publisher's queue.
  const YAML::Node status = YAML::LoadFile((dir_ / "state" / "demo" / "status.json").string());
  ASSERT_TRUE(status["mqtt"].IsMap()) << ReadText(dir_ / "state" / "demo" / "status.json");
  EXPECT_EQ(status["mqtt"]["dropped"].as<long>(), 0);
}

// The broker stops while events flow and comes back on the same port: every
// line still arrives, in order. QoS 1 is at-least-once: a line in flight at
// the outage may arrive twice (a redelivery, dropped before comparing), but
// none may be missing or out of order.
TEST_F(MqttUmbrad, BrokerRestartLosesNoEvent) {
  UMBRA_REQUIRE_PROGRAM(mosquitto, "mosquitto");
  Broker broker(mosquitto, dir_ / "broker", port_);
  ASSERT_TRUE(broker.Start()) << broker.log();
  Subscriber sub(port_, "umbra-test-persistent", /*persistent=*/true);
  ASSERT_TRUE(sub.WaitSubscribed(10));
  // 12 fps: the 175 frames take about 15 s, long enough for an outage in the middle of an event.
  const pid_t pid = testing::SpawnProcess({testing::UmbradBinary().string(), "--config", WriteConfig(12).string()},
                                          dir_ / "umbrad.log");
  ASSERT_GT(pid, 0);
  const std::string events_topic = std::string(kPrefix) + "/demo/events";
  const bool started = testing::WaitFor([&] { return !sub.Payloads(events_topic).empty(); }, 120);
  broker.Stop();
  const std::size_t logged_at_stop = Lines(ReadText(EventsFile())).size();
  std::this_thread::sleep_for(std::chrono::seconds(3));
  const std::size_t logged_during_outage = Lines(ReadText(EventsFile())).size() - logged_at_stop;
  const bool restarted = broker.Start();
  const int rc = testing::WaitExit(pid, 300);
  if (rc == -1) testing::StopProcess(pid);
  ASSERT_TRUE(started) << "no event within 120 s:\n" << UmbradLog();
  ASSERT_TRUE(restarted) << broker.log();
  ASSERT_EQ(rc, 0) << UmbradLog();
  EXPECT_GT(logged_during_outage, 0u) << "no event was logged while the broker was down: the test proves nothing";
  const std::string log = UmbradLog();
  EXPECT_NE(log.find("lost the connection"), std::string::npos) << log;

  const std::vector<std::string> logged = Lines(ReadText(EventsFile()));
  ASSERT_TRUE(testing::WaitFor([&] { return WithoutRedeliveries(sub.Payloads(events_topic)).size() >= logged.size(); }, 20))
      << "received " << WithoutRedeliveries(sub.Payloads(events_topic)).size() << " of " << logged.size() << " lines";
  EXPECT_EQ(WithoutRedeliveries(sub.Payloads(events_topic)), logged);
}

// The publisher on its own: with no broker, lines queue up to queue_max (the
// oldest dropped and counted); once a broker listens on the port, the kept
// lines arrive in order.
TEST(MqttPublisherQueue, KeepsTheNewestLinesWhileUnreachableThenFlushesInOrder) {
  UMBRA_REQUIRE_PROGRAM(mosquitto, "mosquitto");
  const fs::path dir = testing::ScratchDir("mqtt_queue");
  const int port = testing::FreePort();
  ASSERT_GT(port, 0);
  MqttConfig config;
  config.enabled = true;
  config.host = "127.0.0.1";
  config.port = port;
  config.client_id = "umbrad-queue-test";
  config.topic_prefix = kPrefix;
  config.queue_max = 3;
  // A persistent subscription first, so that the lines reach it whenever it reconnects.
  Broker broker(mosquitto, dir / "broker", port);
  ASSERT_TRUE(broker.Start()) << broker.log();
  Subscriber sub(port, "umbra-queue-sub", /*persistent=*/true);
  ASSERT_TRUE(sub.WaitSubscribed(10));
  broker.Stop();
  std::vector<std::string> received;
  {
    MqttPublisher publisher(config, {"cam"});
    for (int i = 1; i <= 5; ++i) publisher.PublishEvent("cam", "{\"line\":" + std::to_string(i) + "}");
    EXPECT_FALSE(publisher.connected());
    EXPECT_EQ(publisher.queue_depth(), 3u);
    EXPECT_EQ(publisher.dropped(), 2);
    ASSERT_TRUE(broker.Start()) << broker.log();
    // The publisher retries with back-off (about 1 s, then 4 s, ...).
    EXPECT_TRUE(testing::WaitFor([&] { return publisher.queue_depth() == 0; }, 30)) << broker.log();
    EXPECT_TRUE(testing::WaitFor([&] { return sub.Payloads(std::string(kPrefix) + "/cam/events").size() >= 3; }, 10));
    received = sub.Payloads(std::string(kPrefix) + "/cam/events");
    EXPECT_EQ(publisher.delivered(), 3);
    EXPECT_EQ(publisher.connects(), 1);
  }
  const std::vector<std::string> expected = {"{\"line\":3}", "{\"line\":4}", "{\"line\":5}"};
  EXPECT_EQ(WithoutRedeliveries(received), expected);
}

// ---- the configuration

fs::path WriteFile(const fs::path& path, const std::string& text) {
  std::ofstream(path) << text;
  return path;
}

std::string LoadError(const fs::path& config) {
  try {
    LoadDaemonConfig(config.string());
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "";
}

const char* kCamera = "cameras:\n  - name: a\n    source: rec\n    model: m.model\n";

TEST(MqttConfig, AbsentMeansOffAndDefaultsApply) {
  const fs::path dir = testing::ScratchDir("mqtt_config");
  const DaemonConfig off = LoadDaemonConfig(WriteFile(dir / "off.yaml", kCamera).string());
  EXPECT_FALSE(off.mqtt.enabled);
  EXPECT_FALSE(off.metrics.enabled);
  const DaemonConfig on = LoadDaemonConfig(WriteFile(dir / "on.yaml", std::string("mqtt: {}\n") + kCamera).string());
  EXPECT_TRUE(on.mqtt.enabled);
  EXPECT_EQ(on.mqtt.port, 1883);
  EXPECT_EQ(on.mqtt.topic_prefix, "umbra");
  EXPECT_EQ(on.mqtt.qos, 1);
  EXPECT_TRUE(on.mqtt.retain_state);
  EXPECT_EQ(on.mqtt.discovery_prefix, "");
  EXPECT_EQ(on.mqtt.queue_max, 10000);
  EXPECT_FALSE(on.cameras[0].mqtt_publish_maps);
}

TEST(MqttConfig, CameraOverridesPublishMapsAndDescribeRoundTrips) {
  const fs::path dir = testing::ScratchDir("mqtt_config");
  WriteFile(dir / "pw", "secret-word\n");
  const DaemonConfig c = LoadDaemonConfig(
      WriteFile(dir / "c.yaml", "mqtt: {host: broker.lan, port: 8883, username: u, password_file: pw, publish_maps: true,"
                                " discovery_prefix: homeassistant}\nmetrics: {listen: 0.0.0.0:9100}\n"
                                "cameras:\n  - {name: a, source: rec, model: m.model}\n"
                                "  - {name: b, source: rec2, model: m.model, mqtt: {publish_maps: false}}\n")
          .string());
  EXPECT_TRUE(c.cameras[0].mqtt_publish_maps);
  EXPECT_FALSE(c.cameras[1].mqtt_publish_maps);
  EXPECT_EQ(c.mqtt.password_file, (dir / "pw").string());
  EXPECT_EQ(c.metrics.host, "0.0.0.0");
  EXPECT_EQ(c.metrics.port, 9100);
  const std::string described = DescribeConfig(c);
  EXPECT_EQ(described.find("secret-word"), std::string::npos) << "the password is never printed";
  const DaemonConfig again = LoadDaemonConfig(WriteFile(dir / "again.yaml", described).string());
  EXPECT_EQ(again.mqtt.host, "broker.lan");
  EXPECT_EQ(again.mqtt.port, 8883);
  EXPECT_EQ(again.mqtt.discovery_prefix, "homeassistant");
  EXPECT_FALSE(again.cameras[1].mqtt_publish_maps);
  EXPECT_EQ(again.metrics.port, 9100);
}

TEST(MqttConfig, BadKeysNameFileLineAndKey) {
  const fs::path dir = testing::ScratchDir("mqtt_config");
  struct Case {
    std::string mqtt, expected;
  };
  const std::vector<Case> cases = {
      {"mqtt:\n  hots: x\n", "bad.yaml:2: mqtt.hots"},
      {"mqtt:\n  port: 70000\n", "bad.yaml:2: mqtt.port"},
      {"mqtt:\n  port: 0\n", "bad.yaml:2: mqtt.port"},
      {"mqtt:\n  qos: 3\n", "bad.yaml:2: mqtt.qos"},
      {"mqtt:\n  username: u\n  password_file: nowhere.pw\n", "bad.yaml:3: mqtt.password_file"},
      {"mqtt:\n  tls: {ca_file: missing-ca.pem}\n", "bad.yaml:2: mqtt.tls.ca_file"},
      {"mqtt:\n  topic_prefix: a/#\n", "bad.yaml:2: mqtt.topic_prefix"},
      {"mqtt:\n  queue_max: 0\n", "bad.yaml:2: mqtt.queue_max"},
      {"metrics:\n  listen: localhost\n", "bad.yaml:2: metrics.listen"},
      {"metrics:\n  listen: 127.0.0.1:99999\n", "bad.yaml:2: metrics.listen"},
  };
  for (const Case& c : cases) {
    const std::string error = LoadError(WriteFile(dir / "bad.yaml", c.mqtt + kCamera));
    EXPECT_NE(error.find(c.expected), std::string::npos) << "for\n" << c.mqtt << "got: " << error;
  }
  const std::string orphan = LoadError(
      WriteFile(dir / "bad.yaml", "cameras:\n  - name: a\n    source: rec\n    model: m.model\n    mqtt: {publish_maps: true}\n"));
  EXPECT_NE(orphan.find("bad.yaml:5: cameras[0].mqtt"), std::string::npos) << orphan;
}

}  // namespace
}  // namespace umbra
