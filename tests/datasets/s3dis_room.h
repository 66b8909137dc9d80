// A synthetic S3DIS room (Area_1/office_1/Annotations/<class>_<k>.txt) with known contents,
// for the importer's tests and for segmenting an imported room.
#pragma once

#include <filesystem>
#include <fstream>
#include <map>
#include <string>

namespace mavis::test {

// A 6 x 4 x 3 m office sampled every 0.1 m: floor, ceiling, a beam under it, four walls (the
// last named wall_10.txt, so indices sort as numbers), a square column, a door and a board on
// the walls, a table and an unknown class ("lamp"). Returns the room folder; `points` gets the
// point count per file.
inline std::filesystem::path WriteS3disRoom(const std::filesystem::path& root, std::map<std::string, int>* points) {
  const std::filesystem::path room = root / "Area_1" / "office_1";
  std::filesystem::create_directories(room / "Annotations");
  constexpr double kStep = 0.1;
  auto write = [&](const std::string& file, auto&& emit) {
    std::ofstream out(room / "Annotations" / file);
    int n = 0;
    emit([&](double x, double y, double z) {
      out << x << ' ' << y << ' ' << z << " 120 110 100\n";
      ++n;
    });
    (*points)[file] = n;
  };
  // Points on [a0, a1) x [b0, b1) with the step.
  auto grid = [](double a0, double a1, double b0, double b1, auto&& at) {
    for (int i = 0; a0 + i * kStep < a1 - 1e-9; ++i) {
      for (int j = 0; b0 + j * kStep < b1 - 1e-9; ++j) at(a0 + i * kStep, b0 + j * kStep);
    }
  };
  write("floor_1.txt", [&](auto p) { grid(0, 6, 0, 4, [&](double x, double y) { p(x, y, 0.0); }); });
  write("ceiling_1.txt", [&](auto p) { grid(0, 6, 0, 4, [&](double x, double y) { p(x, y, 3.0); }); });
  write("beam_1.txt", [&](auto p) { grid(0.2, 5.8, 2.7, 2.95, [&](double x, double z) { p(x, 2.0, z); }); });
  write("wall_1.txt", [&](auto p) { grid(0, 4, 0.1, 2.95, [&](double y, double z) { p(0.0, y, z); }); });
  write("wall_2.txt", [&](auto p) { grid(0, 4, 0.1, 2.95, [&](double y, double z) { p(6.0, y, z); }); });
  write("wall_3.txt", [&](auto p) { grid(0, 6, 0.1, 2.95, [&](double x, double z) { p(x, 0.0, z); }); });
  write("wall_10.txt", [&](auto p) { grid(0, 6, 0.1, 2.95, [&](double x, double z) { p(x, 4.0, z); }); });
  write("column_1.txt", [&](auto p) {
    grid(0, 0.4, 0.1, 2.95, [&](double s, double z) {
      p(2.8 + s, 1.0, z);
      p(3.2, 1.0 + s, z);
      p(3.2 - s, 1.4, z);
      p(2.8, 1.4 - s, z);
    });
  });
  write("door_1.txt", [&](auto p) { grid(1.0, 1.9, 0.1, 2.1, [&](double y, double z) { p(0.02, y, z); }); });
  write("board_1.txt", [&](auto p) { grid(2.0, 4.0, 1.0, 2.0, [&](double x, double z) { p(x, 3.98, z); }); });
  write("table_1.txt", [&](auto p) { grid(4.0, 5.2, 2.5, 3.3, [&](double x, double y) { p(x, y, 0.75); }); });
  write("lamp_1.txt", [&](auto p) { grid(1.0, 1.3, 1.0, 1.3, [&](double x, double y) { p(x, y, 1.2); }); });
  return room;
}

}  // namespace mavis::test
