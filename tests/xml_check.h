// Well-formedness of the XML the project writes (SVG figures), checked by expat: what a browser
// needs before it shows an SVG at all.
#pragma once

#include <expat.h>

#include <string>

#include <fmt/format.h>

namespace mavis::test {

// "" when `text` is well-formed XML, else expat's error with its line and column.
inline std::string XmlError(const std::string& text) {
  XML_Parser parser = XML_ParserCreate("UTF-8");
  std::string error;
  if (XML_Parse(parser, text.data(), static_cast<int>(text.size()), XML_TRUE) == XML_STATUS_ERROR) {
    error = fmt::format("{} at line {}, column {}", XML_ErrorString(XML_GetErrorCode(parser)),
                        XML_GetCurrentLineNumber(parser), XML_GetCurrentColumnNumber(parser));
  }
  XML_ParserFree(parser);
  return error;
}

}  // namespace mavis::test
