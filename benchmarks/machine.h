// What a benchmark ran on, for its JSON: CPU model, cores and load.
#pragma once

#include <cstdio>
#include <fstream>
#include <string>

namespace mavis {

inline std::string CpuModel() {
  std::ifstream in("/proc/cpuinfo");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("model name", 0) == 0) return line.substr(line.find(':') + 2);
  }
  return "unknown";
}

// Standard output of a shell command, trailing white space removed.
inline std::string Shell(const char* command) {
  std::string out;
  if (FILE* pipe = popen(command, "r")) {
    char buffer[256];
    while (std::fgets(buffer, sizeof(buffer), pipe)) out += buffer;
    pclose(pipe);
  }
  while (!out.empty() && (out.back() == '\n' || out.back() == ' ')) out.pop_back();
  return out;
}

inline std::string LoadAverage() { return Shell("cut -d' ' -f1-3 /proc/loadavg"); }

}  // namespace mavis
