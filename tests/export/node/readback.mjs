// Independent read-back of a KTX2 file for sgbake's tests, through ktx-parse (Don McCurdy's
// KTX 2.0 parser): prints the container as JSON and writes each mip level's bytes to
// OUT/level<m>.bin. Besides parsing, it checks what the KTX 2.0 specification fixes from the
// header and the Data Format Descriptor alone: each level's byte length (texel block bytes from
// the DFD's bytesPlane0 times the level's texels, layers and faces), its alignment to
// lcm(block bytes, 4), and that levels are stored from the smallest to the largest.
// usage: node readback.mjs FILE.ktx2 OUTDIR
import { readFileSync, writeFileSync, mkdirSync } from "node:fs";
import { join } from "node:path";
import { read } from "ktx-parse";

const [file, out] = process.argv.slice(2);
const bytes = new Uint8Array(readFileSync(file));
const c = read(bytes);
const dfd = c.dataFormatDescriptor[0];
const block = dfd.bytesPlane[0];
const gcd = (a, b) => (b ? gcd(b, a % b) : a);
const align = (block * 4) / gcd(block, 4);
const problems = [];
mkdirSync(out, { recursive: true });
const levels = c.levels.map((level, m) => {
  const w = Math.max(1, c.pixelWidth >> m), h = Math.max(1, c.pixelHeight >> m);
  const want = w * h * Math.max(1, c.layerCount) * c.faceCount * block;
  const offset = level.levelData.byteOffset;
  if (level.levelData.byteLength !== want) problems.push(`level ${m}: ${level.levelData.byteLength} bytes, expected ${want}`);
  if (offset % align !== 0) problems.push(`level ${m}: offset ${offset} not a multiple of ${align}`);
  if (level.uncompressedByteLength !== level.levelData.byteLength) problems.push(`level ${m}: uncompressed length differs`);
  writeFileSync(join(out, `level${m}.bin`), level.levelData);
  return { width: w, height: h, byteOffset: offset, byteLength: level.levelData.byteLength };
});
for (let m = 1; m < levels.length; m++) {
  if (levels[m].byteOffset >= levels[m - 1].byteOffset) problems.push(`level ${m} is stored after level ${m - 1}`);
}
const keyValue = {};
for (const [k, v] of Object.entries(c.keyValue)) {
  keyValue[k] = typeof v === "string" ? v : Buffer.from(v).toString("utf8").replace(/\0$/, "");
}
console.log(JSON.stringify({
  vkFormat: c.vkFormat, typeSize: c.typeSize, pixelWidth: c.pixelWidth, pixelHeight: c.pixelHeight,
  pixelDepth: c.pixelDepth, layerCount: c.layerCount, faceCount: c.faceCount, levelCount: c.levels.length,
  supercompressionScheme: c.supercompressionScheme,
  dfd: { vendorId: dfd.vendorId, descriptorType: dfd.descriptorType, versionNumber: dfd.versionNumber,
         colorModel: dfd.colorModel, colorPrimaries: dfd.colorPrimaries, transferFunction: dfd.transferFunction,
         bytesPlane0: block, samples: dfd.samples },
  keyValue, levels, problems,
}));
