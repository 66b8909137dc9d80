#include "pipeline/code_identity.h"

#include <algorithm>
#include <stdexcept>

#include "core/hash.h"

namespace mavis {

std::string CodeIdentity(const std::vector<std::string>& units) {
  std::vector<std::string> sorted = units;
  sorted.push_back("pipeline/stages");
  std::sort(sorted.begin(), sorted.end());
  sorted.erase(std::unique(sorted.begin(), sorted.end()), sorted.end());
  std::string listing;
  for (const auto& unit : sorted) {
    auto it = CodeUnits().find(unit);
    if (it == CodeUnits().end()) throw std::logic_error("no code unit '" + unit + "' (cmake/code_identity.cmake)");
    listing += unit + " " + it->second.hash + "\n";
  }
  return Sha256Hex(listing);
}

}  // namespace mavis
