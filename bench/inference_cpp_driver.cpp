// Timing driver of bench/inference_cpp.py:  bench WEIGHTS ROWS CALLS WARMUP TIMES_OUT
// ROWS as training/cpp/check_driver.cpp reads them. One long PlayOn sequence: the rows are pushed
// in a loop (cycle after cycle, never a reset), so every timed call after the warm-up is one
// cycle's whole work: append the row (features + the first layer's projection), the network over
// the window, the target decoding and the blend. TIMES_OUT: per timed call two int64, the wall
// time (steady_clock) and this thread's CPU time (CLOCK_THREAD_CPUTIME_ID, POSIX: what the call
// costs without the time the scheduler gave to other processes), nanoseconds.
#include <time.h>

#include <chrono>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <string>
#include <vector>

#include "ss2d_denoiser.hpp"

int main(int argc, char** argv) {
  if (argc != 6) {
    std::fprintf(stderr, "usage: %s WEIGHTS ROWS CALLS WARMUP TIMES_OUT\n", argv[0]);
    return 2;
  }
  ss2d::Denoiser model(argv[1]);
  std::ifstream in(argv[2], std::ios::binary);
  std::int32_t n = 0;
  in.read(reinterpret_cast<char*>(&n), 4);
  const int size = ss2d::Denoiser::kRowSize;
  std::vector<float> rows(static_cast<std::size_t>(n) * size);
  for (std::int32_t i = 0; i < n; ++i) {
    std::int32_t head[2];
    in.read(reinterpret_cast<char*>(head), 8);
    in.read(reinterpret_cast<char*>(rows.data() + static_cast<std::size_t>(i) * size), 4 * size);
  }
  if (!in || n < 1) {
    std::fprintf(stderr, "bad rows file\n");
    return 2;
  }
  const long calls = std::stol(argv[3]), warmup = std::stol(argv[4]);
  std::vector<std::int64_t> ns(2 * calls);
  auto cpu_ns = [] {
    timespec ts;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return static_cast<std::int64_t>(ts.tv_sec) * 1000000000 + ts.tv_nsec;
  };
  float xy[ss2d::Denoiser::kOutputs];
  double sink = 0.0;
  for (long k = 0; k < warmup + calls; ++k) {
    const float* row = rows.data() + static_cast<std::size_t>(k % n) * size;
    const std::int64_t c0 = cpu_ns();
    const auto t0 = std::chrono::steady_clock::now();
    const bool ready = model.push(row, xy);
    const auto t1 = std::chrono::steady_clock::now();
    const std::int64_t c1 = cpu_ns();
    if (ready) sink += xy[k % ss2d::Denoiser::kOutputs];
    if (k >= warmup) {
      ns[2 * (k - warmup)] = std::chrono::duration_cast<std::chrono::nanoseconds>(t1 - t0).count();
      ns[2 * (k - warmup) + 1] = c1 - c0;
    }
  }
  std::ofstream out(argv[5], std::ios::binary);
  out.write(reinterpret_cast<const char*>(ns.data()), static_cast<std::streamsize>(ns.size() * sizeof(std::int64_t)));
  std::printf("%.6g\n", sink);  // the estimates are used: nothing is optimised away
  return 0;
}
