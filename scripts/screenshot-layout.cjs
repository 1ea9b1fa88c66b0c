// Opens a recording with the packaged Foxglove layout in a Lichtblick web app in headless
// Chromium and screenshots it, once the picture has stopped changing. Run by
// scripts/screenshot-layout.sh, which builds the app and passes the arguments:
//   --app DIR --layout JSON --recording MCAP --time SECONDS --out PNG --chromium PATH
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
const loadTimeoutMs = 600_000;
const settleTimeoutMs = 300_000;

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
    file = args.layout;
  } else {
    file = path.join(args.app, urlPath === "/" ? "index.html" : path.normalize(urlPath));
  }
  if (!file.startsWith(args.app) && file !== args.recording && file !== args.layout) {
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
    // The development build loads 250 MB of scripts: slow on a busy machine.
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
    // The playback bar's grey range spans the whole recording once every panel's messages are
    // loaded (the plots' included); its striped indicator shows while loading goes on.
    await page.waitForFunction(
      () =>
        document.querySelector("[data-testid=progress-plot]") == undefined &&
        [...document.querySelectorAll("div[class*='ProgressPlot-range']")].some(
          (range) => range.style.left === "0%" && range.style.width === "100%",
        ),
      undefined,
      { polling: 1000 },
    );
    // The 3D panel and the plots draw after that: take the picture when two screenshots two
    // seconds apart are the same.
    const deadline = Date.now() + settleTimeoutMs;
    let previous = await page.screenshot();
    for (;;) {
      await page.waitForTimeout(2000);
      const current = await page.screenshot();
      if (current.equals(previous)) {
        break;
      }
      if (Date.now() > deadline) {
        console.error("screenshot-layout: the page kept changing; taking the last picture");
        break;
      }
      previous = current;
    }
    await page.screenshot({ path: args.out });
    console.log(`screenshot-layout: wrote ${args.out}`);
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
