// A reader of the uncompressed KTX 2.0 files sgbake writes (Khronos, "KTX File Format
// Specification" 2.0, sections 3.1-3.12): the header, the level index and each level's images.
// Supercompressed files (a supercompressionScheme other than 0) are refused: sgbake writes none.
// Returns {vkFormat, width, height, layers, faces, levels: [{width, height, images: [[face data]
// per layer]}]}, each image a typed view (Uint8Array, Uint16Array or Float32Array) of its texels,
// rows from y = 0 (KTXorientation "rd"), level 0 the largest.

const KTX2_IDENTIFIER = [0xAB, 0x4B, 0x54, 0x58, 0x20, 0x32, 0x30, 0xBB, 0x0D, 0x0A, 0x1A, 0x0A];

// VkFormat numbers (Vulkan 1.3, VkFormat) of the textures sgbake writes: [bytes per texel, channels, array type].
export const VK_FORMATS = {
  9: {name: "VK_FORMAT_R8_UNORM", bytes: 1, channels: 1, array: Uint8Array},
  70: {name: "VK_FORMAT_R16_UNORM", bytes: 2, channels: 1, array: Uint16Array},
  97: {name: "VK_FORMAT_R16G16B16A16_SFLOAT", bytes: 8, channels: 4, array: Uint16Array},
  109: {name: "VK_FORMAT_R32G32B32A32_SFLOAT", bytes: 16, channels: 4, array: Float32Array},
};

export function parseKtx2(buffer, url) {
  const bytes = new Uint8Array(buffer);
  const fail = (what) => { throw new Error(`${url}: ${what}`); };
  if (bytes.length < 80 || KTX2_IDENTIFIER.some((b, i) => bytes[i] !== b)) fail("not a KTX 2.0 file");
  const view = new DataView(buffer);
  const u32 = (o) => view.getUint32(o, true);
  const u64 = (o) => Number(view.getBigUint64(o, true));
  const header = {
    vkFormat: u32(12), typeSize: u32(16), width: u32(20), height: u32(24), depth: u32(28),
    layers: u32(32), faces: u32(36), levelCount: u32(40), supercompression: u32(44),
  };
  if (header.supercompression !== 0) fail(`supercompression scheme ${header.supercompression} is not read here`);
  const format = VK_FORMATS[header.vkFormat];
  if (!format) fail(`VkFormat ${header.vkFormat} is not one sgbake writes`);
  if (header.depth > 1) fail("3D textures are not read here");
  const layers = Math.max(1, header.layers);
  const levels = [];
  for (let m = 0; m < Math.max(1, header.levelCount); ++m) {
    const offset = u64(80 + 24 * m), length = u64(88 + 24 * m);
    const w = Math.max(1, header.width >> m), h = Math.max(1, header.height >> m);
    const image = w * h * format.bytes;
    if (length !== image * layers * header.faces || offset + length > bytes.length) {
      fail(`level ${m} holds ${length} bytes, ${w}x${h} x ${layers} layers x ${header.faces} faces need ${image * layers * header.faces}`);
    }
    const images = [];
    for (let l = 0; l < layers; ++l) {
      const faces = [];
      for (let f = 0; f < header.faces; ++f) {
        const start = offset + (l * header.faces + f) * image;
        // a copy: typed views need their element alignment, and the level may not have it
        faces.push(new format.array(buffer.slice(start, start + image)));
      }
      images.push(faces);
    }
    levels.push({width: w, height: h, images});
  }
  return {vkFormat: format.name, width: header.width, height: header.height, layers, faces: header.faces, levels};
}
