// Reference recorder: runs KUKA's official FRI 1.15 client SDK
// (ClientApplication + LBRClient) on robot-side datagrams read from files
// and writes what it answers, so that new conformance recordings in the
// fixture format (hardware/tests/fixtures/README.md) come from the official
// client itself. Our code only: the SDK is not in this repository; build
// with `build.sh SDK_DIR` (see README.md here).
//
// Usage: probe_client IN_DIR COUNT OUT_DIR
//   IN_DIR/robot_NNNN.bin  the robot datagrams, in order (NNNN = 0 .. COUNT-1)
//   OUT_DIR/reply_NNNN.bin the reply to datagram NNNN, when one was sent
//   OUT_DIR/steps.jsonl    one line per datagram: what the client did
//
// The application is the probe of the shared fixtures: SDK default monitor()
// and waitForCommand(); command() runs the sine trajectory on joints 1 and 4
// and the IO schedule below; k counts command() calls and restarts at 0 on
// every transition into COMMANDING_ACTIVE.
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iterator>
#include <sstream>
#include <string>
#include <vector>

#include "friClientApplication.h"
#include "friConnectionIf.h"
#include "friException.h"
#include "friLBRClient.h"

using namespace KUKA::FRI;

namespace {

struct Datagram {
  std::vector<char> bytes;
};

class FileConnection : public IConnection {
 public:
  explicit FileConnection(std::vector<Datagram> in) : in_(std::move(in)) {}
  bool open(int, const char*) override { return true; }
  void close() override {}
  bool isOpen() const override { return true; }
  int receive(char* buffer, int maxSize) override {
    if (next_ >= in_.size()) return 0;
    const std::vector<char>& b = in_[next_++].bytes;
    int n = static_cast<int>(b.size()) < maxSize ? static_cast<int>(b.size()) : maxSize;
    std::memcpy(buffer, b.data(), n);
    return n;
  }
  bool send(const char* buffer, int size) override {
    sent_.assign(buffer, buffer + size);
    has_sent_ = true;
    return true;
  }
  bool take_sent(std::vector<char>* out) {
    bool s = has_sent_;
    if (s) *out = sent_;
    has_sent_ = false;
    return s;
  }

 private:
  std::vector<Datagram> in_;
  size_t next_ = 0;
  std::vector<char> sent_;
  bool has_sent_ = false;
};

struct IoEvent {
  unsigned k;
  int kind;  // 0 bool, 1 digital, 2 analog
  const char* name;
  double value;
};

// The shared fixtures' IO schedule (index.json probe.io_events).
const IoEvent kIo[] = {
    {15, 0, "Suction.VacuumOn", 1.0},   {40, 1, "Conveyor.SpeedStep", 3.0},
    {60, 2, "Gripper.Opening", 0.025},  {60, 1, "Conveyor.SpeedStep", 4.0},
    {85, 0, "Suction.VacuumOn", 0.0},   {100, 1, "Conveyor.SpeedStep", 0.0},
};

class Probe : public LBRClient {
 public:
  static constexpr double A1 = 0.05, F1 = 1.25, A4 = 0.08, F4 = 2.0;
  unsigned k = 0;
  // what the last step did, for the step log
  bool commanded = false;
  unsigned last_k = 0;
  double last_t = 0.0;
  std::vector<std::string> io_writes;
  int change_old = -1, change_new = -1;

  void onStateChange(ESessionState oldState, ESessionState newState) override {
    change_old = oldState;
    change_new = newState;
    if (newState == COMMANDING_ACTIVE) k = 0;
  }
  void command() override {
    const double PI = 3.14159265358979323846;
    double q[7];
    std::memcpy(q, robotState().getIpoJointPosition(), sizeof q);
    const double* ipo = robotState().getIpoJointPosition();
    double t = k * robotState().getSampleTime();
    q[0] = ipo[0] + A1 * sin(2.0 * PI * F1 * t);
    q[3] = ipo[3] + A4 * sin(2.0 * PI * F4 * t);
    robotCommand().setJointPosition(q);
    commanded = true;
    last_k = k;
    last_t = t;
    for (const IoEvent& e : kIo) {
      if (e.k != k) continue;
      std::ostringstream s;
      s << "k=" << k << " ";
      if (e.kind == 0) {
        robotCommand().setBooleanIOValue(e.name, e.value != 0.0);
        s << "bool " << e.name << " " << (e.value != 0.0 ? 1 : 0);
      } else if (e.kind == 1) {
        robotCommand().setDigitalIOValue(e.name, static_cast<unsigned long long>(e.value));
        s << "dig " << e.name << " " << static_cast<unsigned long long>(e.value);
      } else {
        robotCommand().setAnalogIOValue(e.name, e.value);
        s << "ana " << e.name << " " << e.value;
      }
      io_writes.push_back(s.str());
    }
    k++;
  }
};

std::vector<char> read_file(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  return std::vector<char>((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
}

std::string name(const std::string& dir, const char* stem, unsigned n) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%s_%04u.bin", stem, n);
  return dir + "/" + buf;
}

std::string quote(const std::string& s) {
  std::string o = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') o += '\\';
    if (c == '\n') { o += "\\n"; continue; }
    o += c;
  }
  return o + "\"";
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 4) {
    std::fprintf(stderr, "usage: %s IN_DIR COUNT OUT_DIR\n", argv[0]);
    return 2;
  }
  std::string in_dir = argv[1], out_dir = argv[3];
  unsigned count = static_cast<unsigned>(std::stoul(argv[2]));
  std::vector<Datagram> in;
  for (unsigned i = 0; i < count; ++i) in.push_back({read_file(name(in_dir, "robot", i))});
  FileConnection conn(in);
  Probe probe;
  ClientApplication app(conn, probe);
  app.connect(30200, NULL);
  std::ofstream log(out_dir + "/steps.jsonl");
  for (unsigned i = 0; i < count; ++i) {
    probe.commanded = false;
    probe.io_writes.clear();
    probe.change_old = probe.change_new = -1;
    bool returned = false;
    std::string exception;
    try {
      returned = app.step();
    } catch (FRIException& e) {
      exception = e.getErrorMessage();
    }
    std::vector<char> reply;
    bool replied = conn.take_sent(&reply);
    if (replied) {
      std::ofstream(name(out_dir, "reply", i), std::ios::binary).write(reply.data(), reply.size());
    }
    log << "{\"n\": " << i << ", \"returned\": " << (returned ? "true" : "false")
        << ", \"replied\": " << (replied ? "true" : "false");
    if (!exception.empty()) log << ", \"exception\": " << quote(exception);
    if (probe.change_new >= 0)
      log << ", \"state_change\": [" << probe.change_old << ", " << probe.change_new << "]";
    if (probe.commanded) {
      char t[64];
      std::snprintf(t, sizeof t, "%.17g", probe.last_t);
      log << ", \"probe_k\": " << probe.last_k << ", \"probe_t\": " << t;
      log << ", \"probe_io_writes\": [";
      for (size_t j = 0; j < probe.io_writes.size(); ++j)
        log << (j ? ", " : "") << quote(probe.io_writes[j]);
      log << "]";
    }
    log << "}\n";
  }
  return 0;
}
