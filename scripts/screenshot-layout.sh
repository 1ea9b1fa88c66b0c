#!/usr/bin/env bash
# Screenshot of the packaged Foxglove layout (config/foxglove/flex_instrument.json) showing a
# recording of the plant, taken in Lichtblick (the open-source fork of Foxglove Studio) built as
# a web app and opened in headless Chromium. Writes doc/watching/layout.png by default.
#
#   scripts/screenshot-layout.sh [RUN.mcap] [OUT.png]
#
# RUN.mcap: a recording of the plant (default: doc/demo/run.mcap, made first by
# `flex-instrument-sim demo --out doc/demo` when it is missing).
#
# Needs git, Node.js >= 20 with npm and corepack, and Chromium (/usr/bin/chromium, or set
# CHROMIUM). The first run builds Lichtblick (about 1.5 GiB of packages, minutes of CPU) into
# ~/.cache/flex_instrument_sim/lichtblick/ and keeps it there; later runs take seconds.
# LICHTBLICK_GIT: where to clone Lichtblick from (default: its GitHub repository).
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
recording="$(realpath -m "${1:-$repo/doc/demo/run.mcap}")"
out="$(realpath -m "${2:-$repo/doc/watching/layout.png}")"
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
        # Five of its pinned packages are not on every npm mirror: take the versions before their
        # last bump (only the type check, lint, ROS 2 .db3 and flatbuffer decoding use them, none
        # of which the picture needs), and build without the type check.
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
        nice -n 19 corepack yarn web:build:dev
    )
    rm -rf "$app.tmp" && cp -r "$src/web/.webpack" "$app.tmp" && mv "$app.tmp" "$app"
fi

if [ ! -f "$driver/node_modules/playwright-core/package.json" ]; then
    mkdir -p "$driver"
    # playwright-core drives the Chromium given; it downloads no browser of its own.
    (cd "$driver" && npm install --silent --no-audit --no-fund --prefix "$driver" playwright-core@1.60.0)
fi

if [ ! -f "$recording" ]; then
    if [ -n "${1:-}" ]; then echo "screenshot-layout: no recording $recording" >&2; exit 2; fi
    "$repo/.venv/bin/flex-instrument-sim" demo --out "$repo/doc/demo"
fi

# The picture shows the run's last instant (the plots show all of it).
end_s="$("$repo/.venv/bin/python" -c '
import sys
from mcap.reader import make_reader
with open(sys.argv[1], "rb") as f:
    print(f"{make_reader(f).get_summary().statistics.message_end_time / 1e9:.9f}")' "$recording")"

mkdir -p "$(dirname "$out")"
NODE_PATH="$driver/node_modules" node "$repo/scripts/screenshot-layout.cjs" --app "$app" \
    --layout "$layout" --recording "$recording" --time "$end_s" --out "$out" --chromium "$chromium"
