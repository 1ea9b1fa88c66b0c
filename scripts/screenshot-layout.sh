#!/usr/bin/env bash
# Screenshot of the packaged Foxglove layout (config/foxglove/flex_instrument.json) showing a
# recording of the plant, taken in Lichtblick (the open-source fork of Foxglove Studio) built as
# a web app and opened in headless Chromium: writes DIR/layout.png.
#
#   scripts/screenshot-layout.sh --out DIR [RUN.mcap]
#
# RUN.mcap: a recording of the plant (default: doc/demo/run.mcap, made first by
# `flex-instrument-sim demo --out doc/demo` when it is missing).
#
# Needs git, Node.js >= 20 with npm and corepack, and Chromium (/usr/bin/chromium, or set
# CHROMIUM). The first run builds Lichtblick into ~/.cache/flex_instrument_sim/lichtblick/ (1.7 GiB
# there; 5 min on 2 cores, 15 when they are busy; webpack peaks at 3.4 GiB of memory) and keeps the
# app (42 MB) there; later runs take 2 to 4 min, most of it the app reading the recording.
# LICHTBLICK_GIT: where to clone Lichtblick from (default: its GitHub repository).
set -euo pipefail
usage="usage: scripts/screenshot-layout.sh --out DIR [RUN.mcap]"
[ "${1:-}" = --out ] && [ -n "${2:-}" ] && [ $# -le 3 ] || { echo "$usage" >&2; exit 2; }
repo="$(cd "$(dirname "$0")/.." && pwd)"
out="$(realpath -m "$2")/layout.png"
recording="$(realpath -m "${3:-$repo/doc/demo/run.mcap}")"
layout="$repo/config/foxglove/flex_instrument.json"
chromium="${CHROMIUM:-/usr/bin/chromium}"

# The Lichtblick release the picture is taken with (v1.28.1).
lichtblick_commit=66adecb99ca4363b1028c750919c9046609f5c85
lichtblick_git="${LICHTBLICK_GIT:-https://github.com/lichtblick-suite/lichtblick.git}"
cache="${XDG_CACHE_HOME:-$HOME/.cache}/flex_instrument_sim/lichtblick"
app="$cache/web-$lichtblick_commit"
driver="$cache/driver"

[ -x "$chromium" ] || { echo "screenshot-layout: no Chromium at $chromium (apt-get install chromium, or set CHROMIUM)" >&2; exit 2; }

if [ ! -f "$app/index.html" ]; then
    src="$cache/src"
    echo "screenshot-layout: building Lichtblick $lichtblick_commit in $src (once)" >&2
    if [ ! -d "$src/.git" ]; then
        rm -rf "$src"
        git clone --quiet --no-checkout "$lichtblick_git" "$src"
    fi
    # Its test fixtures (bag files, an icon's design file) are not needed for the web app.
    git -C "$src" sparse-checkout set --no-cone '/*' '!*.bag' '!*.afdesign'
    git -C "$src" checkout --quiet --force "$lichtblick_commit"
    (
        cd "$src"
        # Five of its pinned packages are not on every npm mirror (not on this project's): take the
        # versions before their last bump. Their users are the lint, the reading of ROS 2 .db3 and
        # flatbuffer messages (none of which the picture needs) and the TypeScript settings (fixed
        # below); the type check, which the older versions would fail, is left out of the build.
        node -e '
            const fs = require("fs");
            const pkg = JSON.parse(fs.readFileSync("package.json"));
            Object.assign(pkg.resolutions, {
                "@lichtblick/tsconfig": "1.0.0", "@lichtblick/eslint-plugin": "1.0.4",
                "@lichtblick/rosbag2": "1.0.0", "@lichtblick/rosbag2-web": "1.0.0",
                "flatbuffers_reflection": "0.0.7" });
            fs.writeFileSync("package.json", JSON.stringify(pkg, null, 2) + "\n");'
        sed -i 's/^\( *\)new ForkTsCheckerWebpackPlugin(/\1false \&\& new ForkTsCheckerWebpackPlugin(/' \
            packages/suite-base/webpack.ts
        export COREPACK_ENABLE_DOWNLOAD_PROMPT=0 COREPACK_NPM_REGISTRY="${COREPACK_NPM_REGISTRY:-https://registry.npmjs.org}"
        export YARN_NPM_REGISTRY_SERVER="${YARN_NPM_REGISTRY_SERVER:-https://registry.npmjs.org}"
        export ELECTRON_SKIP_BINARY_DOWNLOAD=1 PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD=1 HUSKY=0
        nice -n 19 corepack yarn install
        # tsconfig 1.0.0 predates TypeScript 6, which refuses its "node" module resolution; 1.1.2
        # differs from it in exactly this.
        sed -i 's/"moduleResolution": "node"/"moduleResolution": "bundler"/' \
            node_modules/@lichtblick/tsconfig/base.json
        # No source maps: a third of the build's time and most of its size.
        sed -i 's/prodSourceMap: "source-map"/prodSourceMap: false/' web/webpack.config.ts
        nice -n 19 corepack yarn web:build:prod
    )
    rm -rf "$app.tmp" && cp -r "$src/web/.webpack" "$app.tmp" && mv "$app.tmp" "$app"
fi

if [ ! -f "$driver/node_modules/playwright-core/package.json" ]; then
    mkdir -p "$driver"
    # playwright-core drives the Chromium given; it downloads no browser of its own.
    (cd "$driver" && npm install --silent --no-audit --no-fund --prefix "$driver" playwright-core@1.60.0)
fi

if [ ! -f "$recording" ]; then
    if [ -n "${3:-}" ]; then echo "screenshot-layout: no recording $recording" >&2; exit 2; fi
    "$repo/.venv/bin/flex-instrument-sim" demo --out "$repo/doc/demo"
fi

# The 3D panel shows the instant of the run's largest wall force on a node, looking at that node
# (the plots show all of the run, with that instant marked).
echo "screenshot-layout: finding the largest wall force in $recording" >&2
read -r shown_s look_at < <("$repo/.venv/bin/python" -c '
import sys
import numpy as np
from flex_instrument_sim.analysis.streams import load
from flex_instrument_sim.bag.reader import open_recording
forces = load(open_recording(sys.argv[1])).plant.contact_forces
if forces is None:
    sys.exit(f"screenshot-layout: {sys.argv[1]} has no contact/forces")
magnitude_n = np.linalg.norm(forces.values[:, :, 3:6], axis=2)
sample, node = np.unravel_index(magnitude_n.argmax(), magnitude_n.shape)
x, y = forces.values[sample, node, :2]
print(f"{forces.time_s[sample]:.9f} {x:.4f},{y:.4f}")' "$recording")

mkdir -p "$(dirname "$out")"
NODE_PATH="$driver/node_modules" node "$repo/scripts/screenshot-layout.cjs" --app "$app" \
    --layout "$layout" --recording "$recording" --time "$shown_s" --look-at "$look_at" \
    --out "$out" --chromium "$chromium"
# A palette of 256 colours keeps the picture small.
"$repo/.venv/bin/python" -c '
import sys
from PIL import Image
Image.open(sys.argv[1]).convert("RGB").quantize(256).save(sys.argv[1], optimize=True)' "$out"
echo "screenshot-layout: wrote $out" >&2
