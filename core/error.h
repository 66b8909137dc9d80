// Error types: InputError is the user's fault (exit code 2), ExternalError another program's
// (exit 1), everything else is ours (exit 1).
#pragma once

#include <stdexcept>
#include <string>

#include <fmt/format.h>

namespace mavis {

// Bad input: a malformed file, a missing key, an out-of-range option. The message names
// the file, field and value so the user can fix it without reading the code.
class InputError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// A program or job mavis started failed, was cancelled or cannot be followed (a cluster job, its
// scheduler): neither the user's input nor our bug (exit code 1, printed as an error). The
// message names the job and where its log is.
class ExternalError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

template <typename... Args>
[[noreturn]] void ThrowInput(fmt::format_string<Args...> format, Args&&... args) {
  throw InputError(fmt::format(format, std::forward<Args>(args)...));
}

// Throws InputError with the formatted message unless `condition` holds.
#define MAVIS_CHECK_INPUT(condition, ...)            \
  do {                                               \
    if (!(condition)) ::mavis::ThrowInput(__VA_ARGS__); \
  } while (0)

}  // namespace mavis
