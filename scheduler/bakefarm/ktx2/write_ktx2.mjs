// write_ktx2.mjs -- write a bakefarm zone texture as KTX2 through ktx-parse (a maintained KTX2
// serializer).  Called by bakefarm.texture.export_ktx2, which sends one JSON document on stdin:
//   {width, height, channels (4 | 1), levels, levels_file, out, key_values}
// levels_file holds the mip levels, largest first, as little-endian half floats (row 0 first).
// The container: VK_FORMAT_R16G16B16A16_SFLOAT (channels 4) or VK_FORMAT_R16_SFLOAT (1), no
// supercompression, every level explicit, a DFD for linear BT.709 signed floats.
import { readFileSync, writeFileSync } from "node:fs";
import {
  KHR_DF_CHANNEL_RGBSDA_ALPHA,
  KHR_DF_CHANNEL_RGBSDA_BLUE,
  KHR_DF_CHANNEL_RGBSDA_GREEN,
  KHR_DF_CHANNEL_RGBSDA_RED,
  KHR_DF_FLAG_ALPHA_STRAIGHT,
  KHR_DF_KHR_DESCRIPTORTYPE_BASICFORMAT,
  KHR_DF_MODEL_RGBSDA,
  KHR_DF_PRIMARIES_BT709,
  KHR_DF_SAMPLE_DATATYPE_FLOAT,
  KHR_DF_SAMPLE_DATATYPE_SIGNED,
  KHR_DF_TRANSFER_LINEAR,
  KHR_DF_VENDORID_KHRONOS,
  KHR_DF_VERSION,
  KHR_SUPERCOMPRESSION_NONE,
  VK_FORMAT_R16G16B16A16_SFLOAT,
  VK_FORMAT_R16_SFLOAT,
  read,
  write,
} from "ktx-parse";

function fail(msg) {
  process.stderr.write(`write_ktx2: ${msg}\n`);
  process.exit(1);
}

const req = JSON.parse(readFileSync(0, "utf8"));
const { width, height, channels, levels, levels_file, out } = req;
if (![1, 4].includes(channels)) fail(`channels must be 1 or 4, got ${channels}`);
const raw = readFileSync(levels_file);
const texel = 2 * channels;

const channelIds = [KHR_DF_CHANNEL_RGBSDA_RED, KHR_DF_CHANNEL_RGBSDA_GREEN, KHR_DF_CHANNEL_RGBSDA_BLUE,
  KHR_DF_CHANNEL_RGBSDA_ALPHA].slice(0, channels === 4 ? 4 : 1);
const FLOAT_MINUS_ONE = -1082130432; // 0xBF800000 as int32: sampleLower of a signed float channel
const FLOAT_ONE = 1065353216; // 0x3F800000: sampleUpper

const container = {
  vkFormat: channels === 4 ? VK_FORMAT_R16G16B16A16_SFLOAT : VK_FORMAT_R16_SFLOAT,
  typeSize: 2,
  pixelWidth: width,
  pixelHeight: height,
  pixelDepth: 0,
  layerCount: 0,
  faceCount: 1,
  levelCount: levels,
  supercompressionScheme: KHR_SUPERCOMPRESSION_NONE,
  levels: [],
  dataFormatDescriptor: [{
    vendorId: KHR_DF_VENDORID_KHRONOS,
    descriptorType: KHR_DF_KHR_DESCRIPTORTYPE_BASICFORMAT,
    versionNumber: KHR_DF_VERSION,
    colorModel: KHR_DF_MODEL_RGBSDA,
    colorPrimaries: KHR_DF_PRIMARIES_BT709,
    transferFunction: KHR_DF_TRANSFER_LINEAR,
    flags: KHR_DF_FLAG_ALPHA_STRAIGHT,
    texelBlockDimension: [0, 0, 0, 0],
    bytesPlane: [texel, 0, 0, 0, 0, 0, 0, 0],
    samples: channelIds.map((id, i) => ({
      bitOffset: 16 * i,
      bitLength: 15,
      channelType: id | KHR_DF_SAMPLE_DATATYPE_FLOAT | KHR_DF_SAMPLE_DATATYPE_SIGNED,
      samplePosition: [0, 0, 0, 0],
      sampleLower: FLOAT_MINUS_ONE,
      sampleUpper: FLOAT_ONE,
    })),
  }],
  keyValue: { ...(req.key_values || {}) },
  globalData: null,
};

let offset = 0;
for (let k = 0; k < levels; k++) {
  const w = Math.max(1, width >> k);
  const h = Math.max(1, height >> k);
  const n = w * h * texel;
  if (offset + n > raw.length) fail(`levels_file is too short for level ${k} (${w}x${h})`);
  const levelData = new Uint8Array(raw.buffer.slice(raw.byteOffset + offset, raw.byteOffset + offset + n));
  container.levels.push({ levelData, uncompressedByteLength: n });
  offset += n;
}
if (offset !== raw.length) fail(`levels_file has ${raw.length - offset} bytes past the last level`);

const bytes = write(container);
// read it back with the same library: the container must parse and hold what we wrote
const back = read(bytes);
if (back.levels.length !== levels || back.pixelWidth !== width || back.vkFormat !== container.vkFormat)
  fail("read-back of the written container does not match");
writeFileSync(out, bytes);
process.stdout.write(JSON.stringify({ out, bytes: bytes.length }) + "\n");
