// Text placed in HTML and SVG pages (the report, triage's figure).
#pragma once

#include <string>

namespace mavis {

// `s` with < > & " escaped, for element text and attribute values.
std::string EscapeMarkup(const std::string& s);

}  // namespace mavis
