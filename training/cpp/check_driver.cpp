// The check driver of the C++ export (training/export_cpp.py, tests/test_export_cpp.py):
//   check WEIGHTS ROWS OUT MODE
// ROWS: int32 n, then n records (int32 cycle, int32 reset, float32 row[184]), little-endian.
// MODE "reset": reset() where the record's reset flag is set, then push(row); MODE "cycle":
// push(cycle, row), which resets itself at every gap. OUT: n records (int32 ready, float32 xy[22]).
// MODE "written": ROWS is int32 n then n float64 values, OUT n float32 Denoiser::as_written(v).
// A weights file the header refuses: its message on stderr, exit 3.
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <exception>
#include <fstream>
#include <string>
#include <vector>

#include "ss2d_denoiser.hpp"

int main(int argc, char** argv) {
  if (argc != 5) {
    std::fprintf(stderr, "usage: %s WEIGHTS ROWS OUT reset|cycle|written\n", argv[0]);
    return 2;
  }
  const std::string mode = argv[4];
  if (mode == "written") {
    std::ifstream in(argv[2], std::ios::binary);
    std::int32_t n = 0;
    in.read(reinterpret_cast<char*>(&n), 4);
    std::vector<double> v(n);
    in.read(reinterpret_cast<char*>(v.data()), 8 * static_cast<std::streamsize>(n));
    std::vector<float> out(n);
    for (std::int32_t i = 0; i < n; ++i) out[i] = ss2d::Denoiser::as_written(v[i]);
    std::ofstream(argv[3], std::ios::binary).write(reinterpret_cast<const char*>(out.data()), 4 * static_cast<std::streamsize>(n));
    return 0;
  }
  try {
    ss2d::Denoiser model(argv[1]);
    std::ifstream in(argv[2], std::ios::binary);
    std::int32_t n = 0;
    in.read(reinterpret_cast<char*>(&n), 4);
    std::ofstream out(argv[3], std::ios::binary);
    std::vector<float> row(ss2d::Denoiser::kRowSize);
    float xy[ss2d::Denoiser::kOutputs];
    for (std::int32_t i = 0; i < n; ++i) {
      std::int32_t cycle = 0, reset = 0;
      in.read(reinterpret_cast<char*>(&cycle), 4);
      in.read(reinterpret_cast<char*>(&reset), 4);
      in.read(reinterpret_cast<char*>(row.data()), 4 * row.size());
      if (!in) {
        std::fprintf(stderr, "rows file ends at record %d of %d\n", i, n);
        return 2;
      }
      bool ready;
      if (mode == "cycle") {
        ready = model.push(static_cast<long>(cycle), row.data(), xy);
      } else {
        if (reset) model.reset();
        ready = model.push(row.data(), xy);
      }
      if (!ready) std::memset(xy, 0, sizeof xy);
      const std::int32_t r = ready ? 1 : 0;
      out.write(reinterpret_cast<const char*>(&r), 4);
      out.write(reinterpret_cast<const char*>(xy), sizeof xy);
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s\n", e.what());
    return 3;
  }
  return 0;
}
