// core/ply: ReadPly on any bytes; a file that reads must write and read back to the same values.
#include <cstdlib>

#include "core/ply.h"
#include "tests/fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace mavis;
  return fuzz::Run([&] {
    const PlyData ply = ReadPly(fuzz::ScratchFile("in.ply", fuzz::AsText(data, size)));
    // What consumers do with it: typed columns and lists.
    for (const PlyElement& e : ply.elements) {
      for (const PlyProperty& p : e.properties) {
        if (p.is_list) (void)e.GetList<double>(p.name);
        else (void)e.Get<double>(p.name);
      }
    }
    WritePly(fuzz::ScratchDir() / "out.ply", ply);
    const PlyData back = ReadPly(fuzz::ScratchDir() / "out.ply");
    bool same = back.elements.size() == ply.elements.size();
    for (std::size_t i = 0; same && i < ply.elements.size(); ++i) {
      const PlyElement &a = ply.elements[i], &b = back.elements[i];
      same = a.name == b.name && a.count == b.count && a.properties.size() == b.properties.size();
      for (std::size_t k = 0; same && k < a.properties.size(); ++k) {
        const PlyProperty &pa = a.properties[k], &pb = b.properties[k];
        same = pa.name == pb.name && pa.type == pb.type && pa.is_list == pb.is_list && pa.offsets == pb.offsets &&
               pa.NumValues() == pb.NumValues();
        // Values compare as doubles (ascii NaN payloads and -0 need not keep their bits).
        for (std::size_t v = 0; same && v < pa.NumValues(); ++v) {
          const double x = pa.Value<double>(v), y = pb.Value<double>(v);
          same = x == y || (x != x && y != y);
        }
      }
    }
    if (!same) {
      std::fprintf(stderr, "\n*** PLY round trip changed the data\n");
      std::abort();
    }
  });
}
