#!/bin/bash
# usage: agent/apply.sh HELIOS_BASE_DIR EXPORT_DIR
#
# Makes helios-base's sample_player (src/player/sample_player.cpp/.h as ../shared/realgen ships
# them: helios-base 66fd63d plus the extractor) run the exported denoiser on the extractor's
# player: applies agent/sample_player.patch and copies EXPORT_DIR/ss2d_denoiser.hpp (from
# `ss2d models export RUN --format cpp --output EXPORT_DIR`) beside the player's sources, which
# are on the include path already: no CMake change. Then rebuild the player and run it with
# SS2D_DENOISER_WEIGHTS=EXPORT_DIR/ss2d_denoiser.weights (docs/agent.md).
set -euo pipefail
if [ $# -ne 2 ]; then
  echo "usage: $0 HELIOS_BASE_DIR EXPORT_DIR" >&2
  exit 2
fi
H=$1
E=$2
HERE=$(cd "$(dirname "$0")" && pwd)
[ -f "$H/src/player/sample_player.cpp" ] || { echo "$H/src/player/sample_player.cpp: not found (HELIOS_BASE_DIR is the checkout's root)" >&2; exit 2; }
[ -f "$E/ss2d_denoiser.hpp" ] && [ -f "$E/ss2d_denoiser.weights" ] || { echo "$E: no ss2d_denoiser.hpp and .weights (ss2d models export RUN --format cpp --output $E)" >&2; exit 2; }
if grep -q "SamplePlayer::denoise" "$H/src/player/sample_player.cpp"; then
  echo "$H: already patched; header refreshed"
else
  patch -d "$H" -p1 --forward --no-backup-if-mismatch < "$HERE/sample_player.patch"
fi
cp "$E/ss2d_denoiser.hpp" "$H/src/player/ss2d_denoiser.hpp"
echo "rebuild the player (e.g. cmake --build $H/build --target sample_player), then run it with"
echo "  SS2D_DENOISER_WEIGHTS=$(cd "$E" && pwd)/ss2d_denoiser.weights"
