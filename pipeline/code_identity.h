// Which code computed a stage's outputs: build-time hashes of the sources, for the cache key.
#pragma once

#include <map>
#include <string>
#include <vector>

namespace mavis {

struct CodeUnit {
  std::string hash;     // SHA-256 of the unit's files and those of every unit in `reaches`
  std::string reaches;  // the units it includes from, transitively, itself included (space-separated)
};

// Every code unit (a module folder such as "quality", a flight/ subfolder such as
// "flight/perception", or "pipeline/stages" and "pipeline/report"), generated at build time
// by cmake/code_identity.cmake from the sources the binary was built from.
const std::map<std::string, CodeUnit>& CodeUnits();

// The identity of a stage's code: the hashes of `units` and of the stage wrappers
// ("pipeline/stages"). Throws std::logic_error on a unit the table lacks.
std::string CodeIdentity(const std::vector<std::string>& units);

}  // namespace mavis
