// Host test of the firmware's protocol codec against firmware/test_vectors.json.
//   g++ -std=c++17 -Wall -Wextra -Werror -I aerobridge_payload
//       aerobridge_payload/protocol.cpp test/host_test.cpp -o host_test
//   ./host_test test_vectors.json
// The vectors file has one JSON object per line, so a line scanner is enough here.
#include <cstdio>
#include <fstream>
#include <string>
#include <vector>

#include "protocol.h"

namespace {

std::string field(const std::string& line, const std::string& key) {
  const std::string tag = "\"" + key + "\": ";
  size_t at = line.find(tag);
  if (at == std::string::npos) return "";
  at += tag.size();
  if (line[at] == '"') {
    size_t end = line.find('"', at + 1);
    return line.substr(at + 1, end - at - 1);
  }
  size_t end = line.find_first_of(",}", at);
  return line.substr(at, end - at);
}

std::vector<uint8_t> unhex(const std::string& hex) {
  std::vector<uint8_t> out;
  for (size_t i = 0; i + 1 < hex.size(); i += 2) {
    out.push_back(static_cast<uint8_t>(std::stoul(hex.substr(i, 2), nullptr, 16)));
  }
  return out;
}

std::string tohex(const uint8_t* data, size_t len) {
  static const char* digits = "0123456789abcdef";
  std::string out;
  for (size_t i = 0; i < len; ++i) {
    out += digits[data[i] >> 4];
    out += digits[data[i] & 0xF];
  }
  return out;
}

int decode_all(const std::vector<uint8_t>& wire, abp::Frame* last) {
  abp::FrameDecoder dec;
  abp::Frame frame{};
  int count = 0;
  for (uint8_t b : wire) {
    if (dec.feed(b, frame)) {
      ++count;
      if (last != nullptr) *last = frame;
    }
  }
  return count;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: %s test_vectors.json\n", argv[0]);
    return 2;
  }
  std::ifstream in(argv[1]);
  if (!in) {
    std::fprintf(stderr, "cannot open %s\n", argv[1]);
    return 2;
  }
  int checked = 0;
  int failed = 0;
  std::string line;
  while (std::getline(in, line)) {
    const std::string kind = field(line, "kind");
    const std::string name = field(line, "name");
    bool ok = true;
    if (kind == "crc") {
      std::vector<uint8_t> data = unhex(field(line, "data_hex"));
      ok = abp::crc16_ccitt_false(data.data(), data.size()) == std::stoul(field(line, "crc"));
    } else if (kind == "frame") {
      abp::Frame frame{};
      frame.type = static_cast<uint8_t>(std::stoul(field(line, "msg_type")));
      frame.seq = static_cast<uint8_t>(std::stoul(field(line, "seq")));
      std::vector<uint8_t> payload = unhex(field(line, "payload_hex"));
      frame.len = static_cast<uint8_t>(payload.size());
      for (size_t i = 0; i < payload.size(); ++i) frame.payload[i] = payload[i];
      uint8_t wire[abp::kMaxWire];
      size_t n = abp::encode_frame(frame, wire, sizeof wire);
      const std::string want = field(line, "wire_hex");
      ok = tohex(wire, n) == want;
      abp::Frame got{};
      ok = ok && decode_all(unhex(want), &got) == 1 && got.type == frame.type &&
           got.seq == frame.seq && got.len == frame.len &&
           tohex(got.payload, got.len) == field(line, "payload_hex");
    } else if (kind == "invalid") {
      ok = decode_all(unhex(field(line, "wire_hex")), nullptr) == 0;
    } else if (kind == "stream") {
      ok = decode_all(unhex(field(line, "wire_hex")), nullptr) == std::stoi(field(line, "frames"));
    } else {
      continue;
    }
    ++checked;
    if (!ok) {
      ++failed;
      std::printf("FAIL %s %s\n", kind.c_str(), name.c_str());
    }
  }
  std::printf("checked %d vectors, %d failed\n", checked, failed);
  return (failed == 0 && checked > 0) ? 0 : 1;
}
