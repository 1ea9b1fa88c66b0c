// Opens a recording with the packaged Foxglove layout in a Lichtblick web app in headless
// Chromium and screenshots it, once the picture has stopped changing. Run by
// scripts/screenshot-layout.sh, which builds the app and passes the arguments:
//   --app DIR --layout JSON --recording MCAP --time SECONDS --look-at X,Y --out PNG --chromium PATH
// The 3D panel's camera is the layout's, but looking at X, Y (m, frame tube) from closer
// (zoomedDistanceM): at the layout's own view of the whole tube, the tube's walls and the wall
// force arrows, millimetres across, are a pixel or less.
"use strict";
const fs = require("fs");
const http = require("http");
const path = require("path");
const { chromium } = require("playwright-core");

const args = {};
for (let i = 2; i < process.argv.length; i += 2) {
  args[process.argv[i].replace(/^--/, "")] = process.argv[i + 1];
}
const viewport = { width: 1600, height: 900 };
const zoomedDistanceM = 0.2;
const loadTimeoutMs = 600_000;
const settleMs = 15_000;
const pollMs = 2500;

const contentTypes = {
  ".html": "text/html",
  ".js": "text/javascript",
  ".css": "text/css",
  ".json": "application/json",
  ".wasm": "application/wasm",
  ".png": "image/png",
  ".svg": "image/svg+xml",
  ".ttf": "font/ttf",
  ".woff2": "font/woff2",
};

/** Serves the app's files, the layout and the recording (with byte ranges: the app reads an
 *  MCAP file by its index, a range at a time). */
function serve(request, response) {
  const urlPath = decodeURIComponent(new URL(request.url, "http://x").pathname);
  let file;
  if (urlPath === "/recording.mcap") {
    file = args.recording;
  } else if (urlPath === "/flex_instrument.json") {
    response.writeHead(200, { "Content-Type": "application/json" }).end(zoomedLayout());
    return;
  } else {
    file = path.join(args.app, urlPath === "/" ? "index.html" : path.normalize(urlPath));
  }
  if (!file.startsWith(args.app) && file !== args.recording) {
    response.writeHead(403).end();
    return;
  }
  fs.stat(file, (error, stat) => {
    if (error || !stat.isFile()) {
      response.writeHead(404).end();
      return;
    }
    const headers = {
      "Content-Type": contentTypes[path.extname(file)] ?? "application/octet-stream",
      "Accept-Ranges": "bytes",
      "Access-Control-Allow-Origin": "*",
    };
    const range = /^bytes=(\d*)-(\d*)$/.exec(request.headers.range ?? "");
    let start = 0;
    let end = stat.size - 1;
    let status = 200;
    if (range) {
      start = range[1] === "" ? stat.size - Number(range[2]) : Number(range[1]);
      end = range[1] !== "" && range[2] !== "" ? Math.min(Number(range[2]), end) : end;
      status = 206;
      headers["Content-Range"] = `bytes ${start}-${end}/${stat.size}`;
    }
    headers["Content-Length"] = end - start + 1;
    response.writeHead(status, headers);
    if (request.method === "HEAD") {
      response.end();
      return;
    }
    fs.createReadStream(file, { start, end }).pipe(response);
  });
}

/** The layout with its 3D panel looking at --look-at from zoomedDistanceM. */
function zoomedLayout() {
  const layout = JSON.parse(fs.readFileSync(args.layout, "utf8"));
  const [x, y] = args["look-at"].split(",").map(Number);
  for (const [id, config] of Object.entries(layout.configById)) {
    if (id.startsWith("3D!")) {
      config.cameraState.targetOffset = [x, y, 0];
      config.cameraState.distance = zoomedDistanceM;
    }
  }
  return JSON.stringify(layout);
}

async function main() {
  const server = http.createServer(serve);
  await new Promise((resolve) => server.listen(0, "127.0.0.1", resolve));
  const origin = `http://127.0.0.1:${server.address().port}`;
  const userDataDir = fs.mkdtempSync(path.join(require("os").tmpdir(), "layout-chromium-"));
  const context = await chromium.launchPersistentContext(userDataDir, {
    executablePath: args.chromium,
    headless: true,
    viewport,
    deviceScaleFactor: 1,
    colorScheme: "light",
    args: [
      "--no-sandbox",
      "--disable-gpu",
      "--disable-quic",
      "--no-first-run",
      "--disable-background-networking",
      "--disable-component-update",
      "--disable-sync",
      "--use-angle=swiftshader",
      "--enable-unsafe-swiftshader",
    ],
  });
  try {
    const page = context.pages()[0] ?? (await context.newPage());
    // A busy machine takes minutes to read a recording of 100 s.
    page.setDefaultTimeout(loadTimeoutMs);
    page.on("pageerror", (error) => console.error(`screenshot-layout: page error: ${error.message}`));
    const query = new URLSearchParams({
      ds: "remote-file",
      "ds.url": `${origin}/recording.mcap`,
      layoutUrl: `${origin}/flex_instrument.json`,
      time: args.time,
    });
    await page.goto(`${origin}/?${query}`);
    await page.waitForSelector("canvas");
    // The picture is of the panels: close the sidebar the app opens on a first start.
    await page.locator("[data-testid=sidebar-close-left]").click();
    // The plots fill in as the app reads the whole recording, the 3D panel draws the messages
    // at --time: take the picture once the page has stayed the same for settleMs.
    const deadline = Date.now() + loadTimeoutMs;
    let previous = await page.screenshot();
    let sameSince = Date.now();
    while (Date.now() - sameSince < settleMs) {
      await page.waitForTimeout(pollMs);
      const current = await page.screenshot();
      if (!current.equals(previous)) {
        sameSince = Date.now();
        previous = current;
      }
      if (Date.now() > deadline) {
        console.error("screenshot-layout: the page kept changing; taking the last picture");
        break;
      }
    }
    await page.screenshot({ path: args.out });
  } finally {
    await context.close();
    server.close();
    fs.rmSync(userDataDir, { recursive: true, force: true });
  }
}

main().catch((error) => {
  console.error(`screenshot-layout: ${error.message}`);
  process.exit(1);
});
