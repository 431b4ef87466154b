// The sgbake viewer: draws a bake in WebGL2 from its engine manifest (<scene>.sgbake.json), the
// KTX2 files it names and the runtime's example shaders bundled for GLSL ES 3.00 (docs/viewer.md).
// view.json (written by `sgbake view`) adds what the manifest leaves in the USD scene: the meshes'
// corners, the start camera, and the std140 offsets of the example shaders' two blocks.
// Query parameters: width, height (the canvas, default the window), exposure (stops), diffuse,
// specular, ssdf, occluders, backdrop (0 or 1), capture=1 (write the first frame as a PNG data URL into
// #sgbake-capture, for tests), report=URL (POST the same there as JSON). Every GL error and
// shader log goes to console.error and #sgbake-log.

import {parseKtx2} from "./ktx2.js";

const params = new URLSearchParams(location.search);
const flag = (name) => params.get(name) !== "0";
const state = {
  exposure: Number(params.get("exposure") ?? 0), diffuse: flag("diffuse"), specular: flag("specular"),
  ssdf: flag("ssdf"), occluders: flag("occluders"), backdrop: flag("backdrop"), yaw: 0, pitch: 0, zoom: 1,
};
const DOMAIN_CODES = {none: 0, vertex: 1, texel: 2, volume: 3};
const problems = [];

function report(message) {
  problems.push(message);
  console.error(`sgbake view: ${message}`);
  const log = document.getElementById("sgbake-log");
  if (log) log.textContent += message + "\n";
}

function checkGl(gl, where) {
  for (let e = gl.getError(), n = 0; e !== gl.NO_ERROR && n < 8; e = gl.getError(), ++n) {
    report(`WebGL error 0x${e.toString(16)} (${where})`);
  }
}

async function fetchOk(url, kind) {
  const response = await fetch(url);
  if (!response.ok) throw new Error(`${url}: HTTP ${response.status}`);
  return kind === "json" ? response.json() : kind === "text" ? response.text() : response.arrayBuffer();
}

// ---------------------------------------------------------------------------------------------
// shaders

function compile(gl, type, source, name) {
  const shader = gl.createShader(type);
  gl.shaderSource(shader, source);
  gl.compileShader(shader);
  const log = gl.getShaderInfoLog(shader);
  if (!gl.getShaderParameter(shader, gl.COMPILE_STATUS)) throw new Error(`${name} does not compile: ${log}`);
  if (log && log.trim()) console.warn(`${name}: ${log}`);
  return shader;
}

function link(gl, vertex, fragment, name) {
  const program = gl.createProgram();
  gl.attachShader(program, compile(gl, gl.VERTEX_SHADER, vertex, `${name}.vert`));
  gl.attachShader(program, compile(gl, gl.FRAGMENT_SHADER, fragment, `${name}.frag`));
  gl.linkProgram(program);
  if (!gl.getProgramParameter(program, gl.LINK_STATUS)) {
    throw new Error(`${name} does not link: ${gl.getProgramInfoLog(program)}`);
  }
  return program;
}

// The backdrop and the display transform: the environment where no surface was drawn (the chain's
// sharpest level times the light's scale), then exposure, the ACES fit of Narkowicz 2015 and the
// sRGB OETF of IEC 61966-2-1, as sgbake.render.tonemap does for `sgbake render`'s PNGs.
const DISPLAY_VERTEX = `#version 300 es
void main() {
  vec2 corner = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));
  gl_Position = vec4(corner * 2.0 - 1.0, 0.0, 1.0);
}`;
const DISPLAY_FRAGMENT = `#version 300 es
precision highp float;
uniform sampler2D sgViewRadiance;
uniform samplerCube sgViewBackdrop;
uniform mat3 sgViewToWorld;
uniform vec2 sgViewTan;
uniform vec2 sgViewSize;
uniform vec3 sgViewLightScale;
uniform float sgViewExposure;
uniform int sgViewBackdropOn;
out vec4 color;
vec3 srgb(vec3 x) {
  x = clamp(x, 0.0, 1.0);
  return mix(1.055 * pow(x, vec3(1.0 / 2.4)) - 0.055, 12.92 * x, vec3(lessThanEqual(x, vec3(0.0031308))));
}
void main() {
  vec4 c = texelFetch(sgViewRadiance, ivec2(gl_FragCoord.xy), 0);
  vec3 rgb = c.rgb;
  if (c.a < 0.5) {
    vec2 ndc = gl_FragCoord.xy / sgViewSize * 2.0 - 1.0;
    vec3 d = normalize(sgViewToWorld * vec3(ndc * sgViewTan, -1.0));
    rgb = sgViewBackdropOn != 0 ? textureLod(sgViewBackdrop, d, 0.0).rgb * sgViewLightScale : vec3(0.0);
  }
  vec3 x = max(rgb, vec3(0.0)) * exp2(sgViewExposure);
  vec3 y = clamp(x * (2.51 * x + 0.03) / (x * (2.43 * x + 0.59) + 0.14), 0.0, 1.0);
  color = vec4(srgb(y), 1.0);
}`;

// ---------------------------------------------------------------------------------------------
// textures (docs/engine-output.md, "The KTX2 files")

function uploadChain(gl, ktx) {
  const tex = gl.createTexture();
  gl.bindTexture(gl.TEXTURE_CUBE_MAP, tex);
  const half = ktx.vkFormat === "VK_FORMAT_R16G16B16A16_SFLOAT";
  gl.texStorage2D(gl.TEXTURE_CUBE_MAP, ktx.levels.length, half ? gl.RGBA16F : gl.RGBA32F, ktx.width, ktx.height);
  ktx.levels.forEach((level, m) => level.images[0].forEach((face, f) => {
    gl.texSubImage2D(gl.TEXTURE_CUBE_MAP_POSITIVE_X + f, m, 0, 0, level.width, level.height, gl.RGBA,
                     half ? gl.HALF_FLOAT : gl.FLOAT, face);
  }));
  // trilinear, as the GL preview binds it (ES 3.0 filters across cube faces seamlessly)
  gl.texParameteri(gl.TEXTURE_CUBE_MAP, gl.TEXTURE_MIN_FILTER, ktx.levels.length > 1 ? gl.LINEAR_MIPMAP_LINEAR : gl.LINEAR);
  gl.texParameteri(gl.TEXTURE_CUBE_MAP, gl.TEXTURE_MAG_FILTER, gl.LINEAR);
  return tex;
}

function texture2d(gl, width, height, internal, format, type, data, filter) {
  const tex = gl.createTexture();
  gl.bindTexture(gl.TEXTURE_2D, tex);
  gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
  gl.texImage2D(gl.TEXTURE_2D, 0, internal, width, height, 0, format, type, data);
  for (const p of [gl.TEXTURE_MIN_FILTER, gl.TEXTURE_MAG_FILTER]) gl.texParameteri(gl.TEXTURE_2D, p, filter);
  for (const p of [gl.TEXTURE_WRAP_S, gl.TEXTURE_WRAP_T]) gl.texParameteri(gl.TEXTURE_2D, p, gl.CLAMP_TO_EDGE);
  return tex;
}

// One table of the array as its own sampler2D (the preview's default build binds each
// material's table alone); RGBA32F read with texelFetch, so nearest filtering is enough.
function uploadBrdfLayers(gl, ktx) {
  const level = ktx.levels[0];
  return level.images.map((faces) => texture2d(gl, level.width, level.height, gl.RGBA32F, gl.RGBA, gl.FLOAT,
                                               faces[0], gl.NEAREST));
}

// R8 codes as GL_R8 (the UNORM value v = k / 255 in the shader); WebGL2 has no R16 UNORM, so R16
// atlases go up as GL_R32F of v = k / 65535 (docs/engine-output.md).
function uploadAtlas(gl, ktx) {
  const level = ktx.levels[0], data = level.images[0][0];
  if (ktx.vkFormat === "VK_FORMAT_R8_UNORM") {
    return texture2d(gl, level.width, level.height, gl.R8, gl.RED, gl.UNSIGNED_BYTE, data, gl.NEAREST);
  }
  const v = new Float32Array(data.length);
  for (let i = 0; i < data.length; ++i) v[i] = data[i] / 65535;
  return texture2d(gl, level.width, level.height, gl.R32F, gl.RED, gl.FLOAT, v, gl.NEAREST);
}

async function loadTextures(gl, manifest, base) {
  const url = (entry) => new URL(entry.file, base).href;
  const ktx = async (entry) => parseKtx2(await fetchOk(url(entry), "bytes"), entry.file);
  const chain = manifest.lighting.prefiltered;
  const jobs = [chain ? ktx(chain.texture) : null, ...manifest.brdf.textures.map(ktx)];
  const atlases = {};
  for (const mesh of manifest.meshes) {
    const vis = mesh.visibility;
    if (vis.atlas) atlases[mesh.prim + "#own"] = ktx(vis.atlas);
    if (vis.sceneVolume) atlases[mesh.prim + "#scene"] = ktx(vis.sceneVolume.atlas);
  }
  const [chainKtx, ...brdfKtx] = await Promise.all(jobs);
  const out = {chain: chainKtx ? uploadChain(gl, chainKtx) : null, brdf: brdfKtx.map((k) => uploadBrdfLayers(gl, k)),
               atlases: {}};
  for (const [key, job] of Object.entries(atlases)) out.atlases[key] = uploadAtlas(gl, await job);
  const black = new Float32Array(24);
  out.dummyCube = gl.createTexture();
  gl.bindTexture(gl.TEXTURE_CUBE_MAP, out.dummyCube);
  for (let f = 0; f < 6; ++f) {
    gl.texImage2D(gl.TEXTURE_CUBE_MAP_POSITIVE_X + f, 0, gl.RGBA32F, 1, 1, 0, gl.RGBA, gl.FLOAT, black.subarray(0, 4));
  }
  out.dummy2d = texture2d(gl, 1, 1, gl.RGBA32F, gl.RGBA, gl.FLOAT, black.subarray(0, 4), gl.NEAREST);
  out.dummyAtlas = texture2d(gl, 1, 1, gl.R8, gl.RED, gl.UNSIGNED_BYTE, new Uint8Array(1), gl.NEAREST);
  return out;
}

// ---------------------------------------------------------------------------------------------
// blocks (std140)

// SgbakeLighting (sgbake/lighting.glsl): vec4 axis+sharpness[L], vec4 amplitude[L],
// float levels[M] (as vec4[M / 4]), ivec4 counts, vec4 scale.
function lightingBlock(lighting, maxLobes, maxLevels) {
  const buffer = new ArrayBuffer(32 * maxLobes + 4 * maxLevels + 32);
  const f = new Float32Array(buffer), i = new Int32Array(buffer);
  const lobes = lighting.lobes, k = lobes.count;
  if (k > maxLobes) throw new Error(`the light has ${k} lobes, more than SGBAKE_LIGHTING_MAX_LOBES = ${maxLobes}`);
  for (let j = 0; j < k; ++j) {
    f.set([...lobes.axis[j], lobes.sharpness[j]], 4 * j);
    f.set([...lobes.amplitude[j], 0], 4 * (maxLobes + j));
  }
  const levels = lighting.prefiltered ? lighting.prefiltered.levelSharpness : [];
  if (levels.length > maxLevels) throw new Error(`${levels.length} chain levels exceed SGBAKE_LIGHTING_MAX_LEVELS`);
  f.set(levels, 8 * maxLobes);
  const counts = (32 * maxLobes + 4 * maxLevels) / 4;
  i.set([k, levels.length, 0, 0], counts);
  f.set([...lighting.lightScale.rgb, 0], counts + 4);
  return buffer;
}

function packBlock(layout, values) {
  const buffer = new ArrayBuffer(layout.size);
  const f = new Float32Array(buffer), i = new Int32Array(buffer);
  for (const [name, value] of Object.entries(values)) {
    if (!(name in layout.members)) throw new Error(`block has no member ${name}`);
    const [offset, type, count] = layout.members[name];
    const data = [].concat(value).flat(2);
    if (data.length !== count) throw new Error(`block member ${name} takes ${count} values, got ${data.length}`);
    (type === "int32" ? i : f).set(data, offset / 4);
  }
  return buffer;
}

// SgbakeOccluders (sgbake/occluders.glsl): ivec4 count (x = M), vec4 spheres[SGBAKE_OCCLUDERS_MAX],
// world-space centre and radius: the spheres of every other moving prim, posed at view.time by
// `sgbake view` (the manifest holds them in each prim's own frame). Occluders off: M = 0.
function occluderBlock(spheres, maxOccluders) {
  const buffer = new ArrayBuffer(16 + 16 * maxOccluders);
  const list = state.occluders ? spheres || [] : [];
  if (list.length > maxOccluders) throw new Error(`${list.length} occluder spheres exceed SGBAKE_OCCLUDERS_MAX = ${maxOccluders}`);
  new Int32Array(buffer, 0, 4).set([list.length, 0, 0, 0]);
  new Float32Array(buffer, 16).set(list.flat());
  return buffer;
}

function mat3Std140(m) {  // rows of m -> three padded columns
  return [0, 1, 2].flatMap((c) => [m[0][c], m[1][c], m[2][c], 0]);
}

// ---------------------------------------------------------------------------------------------
// camera: the scene's, turned about the centre of the scene's bounds

function rotate(v, axis, angle) {  // Rodrigues' rotation formula
  const c = Math.cos(angle), s = Math.sin(angle);
  const d = axis[0] * v[0] + axis[1] * v[1] + axis[2] * v[2];
  const x = [axis[1] * v[2] - axis[2] * v[1], axis[2] * v[0] - axis[0] * v[2], axis[0] * v[1] - axis[1] * v[0]];
  return [0, 1, 2].map((k) => v[k] * c + x[k] * s + axis[k] * d * (1 - c));
}

function cameraNow(start) {
  const cols = [0, 1, 2].map((c) => start.toWorld.map((row) => row[c]));  // right, up, back
  const [lo, hi] = start.bounds;
  const centre = [0, 1, 2].map((k) => 0.5 * (lo[k] + hi[k]));
  const size = Math.hypot(...[0, 1, 2].map((k) => hi[k] - lo[k])) || 1;
  const back = cols[2];
  const depth = Math.max(-[0, 1, 2].reduce((s, k) => s + (centre[k] - start.eye[k]) * back[k], 0), 1e-3 * size);
  const target = [0, 1, 2].map((k) => start.eye[k] - back[k] * depth);
  const turn = (v) => rotate(rotate(v, cols[0], state.pitch), [0, 1, 0], state.yaw);
  const offset = turn([0, 1, 2].map((k) => (start.eye[k] - target[k]) * state.zoom));
  const axes = cols.map(turn);
  return {eye: [0, 1, 2].map((k) => target[k] + offset[k]), axes, fovY: start.fovY, near: start.near, far: start.far};
}

// Column-major view-projection (sgbake.render.camera.Camera.view_matrix / projection_matrix).
function viewProjection(cam, width, height) {
  const f = 1 / Math.tan(0.5 * cam.fovY), n = cam.near, fa = cam.far;
  const p = [[f * height / width, 0, 0, 0], [0, f, 0, 0], [0, 0, (fa + n) / (n - fa), 2 * fa * n / (n - fa)], [0, 0, -1, 0]];
  const v = [0, 1, 2].map((r) => [...cam.axes[r], -cam.axes[r].reduce((s, a, k) => s + a * cam.eye[k], 0)]);
  v.push([0, 0, 0, 1]);
  const out = new Float32Array(16);
  for (let r = 0; r < 4; ++r) for (let c = 0; c < 4; ++c) {
    out[c * 4 + r] = [0, 1, 2, 3].reduce((s, k) => s + p[r][k] * v[k][c], 0);
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
// meshes

async function loadMesh(gl, program, entry) {
  const bytes = await fetchOk(entry.file, "bytes");
  const n = entry.corners, a = entry.attributes;
  const floats = (name) => new Float32Array(bytes, a[name].offset, n * a[name].components);
  const points = new Int32Array(bytes, a.point.offset, n);
  const ids = new Int32Array(3 * n), bary = new Float32Array(3 * n);
  for (let c = 0; c < n; ++c) {
    const t = c - (c % 3);
    ids.set([points[t], points[t + 1], points[t + 2]], 3 * c);
    bary[3 * c + (c % 3)] = 1;
  }
  const vao = gl.createVertexArray();
  gl.bindVertexArray(vao);
  const attribute = (name, data, size, integer) => {
    const location = gl.getAttribLocation(program, name);
    if (location < 0) return;
    gl.bindBuffer(gl.ARRAY_BUFFER, gl.createBuffer());
    gl.bufferData(gl.ARRAY_BUFFER, data, gl.STATIC_DRAW);
    gl.enableVertexAttribArray(location);
    if (integer) gl.vertexAttribIPointer(location, size, gl.INT, 0, 0);
    else gl.vertexAttribPointer(location, size, gl.FLOAT, false, 0, 0);
  };
  attribute("sgPosition", floats("position"), 3);
  attribute("sgNormal", floats("normal"), 3);
  attribute("sgSsdfIds", ids, 3, true);
  attribute("sgBarycentric", bary, 3);
  attribute("sgLightmapUv", floats("lightmap"), 2);
  gl.bindVertexArray(null);
  return {vao, count: n, entry};
}

// ---------------------------------------------------------------------------------------------
// one draw's inputs

const FALLBACKS = {diffuseColor: [0.18, 0.18, 0.18], specularColor: [0, 0, 0], metallic: 0, roughness: 0.5,
                   ior: 1.5, useSpecularWorkflow: 0};

// UsdPreviewSurface inputs of the draw; with the diffuse term off the material goes through the
// specular workflow with kd = 0 and the f0 sgMaterialFromPreviewSurface would have made.
function surface(material) {
  const p = {...FALLBACKS, ...(material ? material.previewSurface : {})};
  const s = {diffuseColor: p.diffuseColor, specularColor: p.specularColor, metallic: p.metallic,
             roughness: p.roughness, ior: p.ior, useSpecularWorkflow: p.useSpecularWorkflow ? 1 : 0};
  if (!state.diffuse) {
    const k = Math.min(Math.max(p.metallic, 0), 1), d = ((1 - p.ior) / (1 + p.ior)) ** 2;
    s.specularColor = s.useSpecularWorkflow ? p.specularColor : p.diffuseColor.map((c) => d + (c - d) * k);
    s.diffuseColor = [0, 0, 0];
    s.useSpecularWorkflow = 1;
  }
  return {sgDiffuseColor: s.diffuseColor, sgSpecularColor: s.specularColor, sgMetallic: s.metallic,
          sgRoughness: s.roughness, sgIor: s.ior, sgUseSpecularWorkflow: s.useSpecularWorkflow};
}

function ssdfValues(vis, mesh, atlases) {
  const domain = vis.domain;
  const usable = domain !== "none" && !(domain === "texel" && !mesh.entry.lightmap);
  const on = state.ssdf && usable && atlases[mesh.entry.prim + "#own"];
  const values = {sgSsdfEnabled: on ? DOMAIN_CODES[domain] : 0, sgSsdfFrame: mat3Std140(mesh.entry.ssdfFrame)};
  if (usable) {
    values.sgSsdfTiles = [vis.tileSize, vis.gutter, vis.storedResolution, vis.tilesPerRow];
    values.sgSsdfDequantize = vis.encoding.dequantize;
    if (domain === "texel") values.sgSsdfLightmapSize = vis.lightmapSize;
    if (domain === "volume") {
      Object.assign(values, {sgSsdfVolumeDims: vis.volumeDims, sgSsdfVolumeLower: vis.volumeBox[0],
                             sgSsdfVolumeUpper: vis.volumeBox[1]});
    }
  }
  const scene = vis.sceneVolume;
  values.sgSceneEnabled = state.ssdf && scene ? 1 : 0;
  if (scene) {
    Object.assign(values, {sgSceneTiles: [scene.tileSize, scene.gutter, scene.storedResolution, scene.tilesPerRow],
                           sgSceneVolumeDims: scene.volumeDims, sgSceneVolumeLower: scene.volumeBox[0],
                           sgSceneVolumeUpper: scene.volumeBox[1]});
  }
  return values;
}

// ---------------------------------------------------------------------------------------------
// the frame

class Viewer {
  constructor(gl, view, manifest, programs, textures, meshes) {
    Object.assign(this, {gl, view, manifest, textures, meshes});
    [this.program, this.display] = programs;
    this.bind = (key) => manifest.bindings[key];
    this.materials = Object.fromEntries(manifest.materials.map((m) => [m.prim, m]));
    this.visibility = Object.fromEntries(manifest.meshes.map((m) => [m.prim, m.visibility]));
    this.blocks = {};
    for (const key of ["LIGHTING", "BRDF_INFO", "EXAMPLE_VIEW", "EXAMPLE_DRAW", "OCCLUDERS"]) {
      const index = gl.getUniformBlockIndex(this.program, this.bind(key).name);
      if (index === gl.INVALID_INDEX) continue;
      gl.uniformBlockBinding(this.program, index, this.bind(key).binding);
      this.blocks[key] = gl.createBuffer();
      gl.bindBufferBase(gl.UNIFORM_BUFFER, this.bind(key).binding, this.blocks[key]);
      // the driver may report a std140 block without its tail padding: never less than the host writes
      const written = {LIGHTING: 32 * view.maxLobes + 4 * view.maxLevels + 32, BRDF_INFO: 16,
                       EXAMPLE_VIEW: view.blocks.EXAMPLE_VIEW.size, EXAMPLE_DRAW: view.blocks.EXAMPLE_DRAW.size,
                       OCCLUDERS: 16 + 16 * view.maxOccluders}[key];
      const size = gl.getActiveUniformBlockParameter(this.program, index, gl.UNIFORM_BLOCK_DATA_SIZE);
      gl.bufferData(gl.UNIFORM_BUFFER, Math.max(size, written), gl.DYNAMIC_DRAW);
    }
    this.write("LIGHTING", lightingBlock(manifest.lighting, view.maxLobes, view.maxLevels));
  }

  write(key, data) {
    const gl = this.gl;
    if (!this.blocks[key]) return;
    gl.bindBuffer(gl.UNIFORM_BUFFER, this.blocks[key]);
    gl.bufferSubData(gl.UNIFORM_BUFFER, 0, new Uint8Array(data));
  }

  sampler(program, name, unit, target, texture) {
    const gl = this.gl;
    gl.activeTexture(gl.TEXTURE0 + unit);
    gl.bindTexture(target, texture);
    const location = gl.getUniformLocation(program, name);
    if (location) gl.uniform1i(location, unit);
  }

  target(width, height) {
    const gl = this.gl;
    if (this.fbo && this.size[0] === width && this.size[1] === height) return;
    this.size = [width, height];
    this.color = texture2d(gl, width, height, gl.RGBA32F, gl.RGBA, gl.FLOAT, null, gl.NEAREST);
    const depth = gl.createRenderbuffer();
    gl.bindRenderbuffer(gl.RENDERBUFFER, depth);
    gl.renderbufferStorage(gl.RENDERBUFFER, gl.DEPTH_COMPONENT24, width, height);
    this.fbo = gl.createFramebuffer();
    gl.bindFramebuffer(gl.FRAMEBUFFER, this.fbo);
    gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.TEXTURE_2D, this.color, 0);
    gl.framebufferRenderbuffer(gl.FRAMEBUFFER, gl.DEPTH_ATTACHMENT, gl.RENDERBUFFER, depth);
    if (gl.checkFramebufferStatus(gl.FRAMEBUFFER) !== gl.FRAMEBUFFER_COMPLETE) report("the RGBA32F framebuffer is incomplete");
  }

  brdf(material) {
    const table = material && material.table !== null && material.table !== undefined ? this.manifest.brdf.tables[material.table] : null;
    const on = state.specular && table && this.manifest.lighting.prefiltered;
    return {info: on ? table.info : [0, 0, 1, 0], texture: table ? this.textures.brdf[table.texture][table.layer] : null};
  }

  draw() {
    const gl = this.gl, [width, height] = [gl.drawingBufferWidth, gl.drawingBufferHeight];
    const cam = cameraNow(this.view.camera);
    this.target(width, height);
    gl.bindFramebuffer(gl.FRAMEBUFFER, this.fbo);
    gl.viewport(0, 0, width, height);
    gl.enable(gl.DEPTH_TEST);
    gl.disable(gl.CULL_FACE);
    gl.clearColor(0, 0, 0, 0);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    gl.useProgram(this.program);
    this.write("EXAMPLE_VIEW", packBlock(this.view.blocks.EXAMPLE_VIEW, {sgViewProjection: [...viewProjection(cam, width, height)]}));
    const t = this.textures;
    this.sampler(this.program, this.bind("PREFILTERED_MAP").name, this.bind("PREFILTERED_MAP").binding,
                 gl.TEXTURE_CUBE_MAP, t.chain || t.dummyCube);
    for (const mesh of this.meshes) {
      const material = this.materials[mesh.entry.material];
      const vis = this.visibility[mesh.entry.prim] || {domain: "none"};
      const brdf = this.brdf(material);
      this.write("BRDF_INFO", new Float32Array(brdf.info).buffer);
      this.write("EXAMPLE_DRAW", packBlock(this.view.blocks.EXAMPLE_DRAW, {
        ...surface(material), sgEyePosition: cam.eye, sgBrdfLayer: 0, ...ssdfValues(vis, mesh, t.atlases)}));
      if (this.blocks.OCCLUDERS) this.write("OCCLUDERS", occluderBlock(mesh.entry.occluders, this.view.maxOccluders));
      this.sampler(this.program, this.bind("BRDF_LUT").name, this.bind("BRDF_LUT").binding, gl.TEXTURE_2D,
                   brdf.texture || t.dummy2d);
      this.sampler(this.program, this.bind("SSDF_ATLAS").name, this.bind("SSDF_ATLAS").binding, gl.TEXTURE_2D,
                   t.atlases[mesh.entry.prim + "#own"] || t.dummyAtlas);
      this.sampler(this.program, this.bind("SCENE_ATLAS").name, this.bind("SCENE_ATLAS").binding, gl.TEXTURE_2D,
                   t.atlases[mesh.entry.prim + "#scene"] || t.dummyAtlas);
      gl.bindVertexArray(mesh.vao);
      gl.drawArrays(gl.TRIANGLES, 0, mesh.count);
    }
    gl.bindVertexArray(null);
    this.present(cam, width, height);
    checkGl(gl, "frame");
  }

  present(cam, width, height) {
    const gl = this.gl, d = this.display;
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    gl.viewport(0, 0, width, height);
    gl.disable(gl.DEPTH_TEST);
    gl.useProgram(d);
    this.sampler(d, "sgViewRadiance", 0, gl.TEXTURE_2D, this.color);
    this.sampler(d, "sgViewBackdrop", 1, gl.TEXTURE_CUBE_MAP, this.textures.chain || this.textures.dummyCube);
    const axes = cam.axes;  // columns of the camera-to-world rotation
    gl.uniformMatrix3fv(gl.getUniformLocation(d, "sgViewToWorld"), false, [...axes[0], ...axes[1], ...axes[2]]);
    const tan = Math.tan(0.5 * cam.fovY);
    gl.uniform2f(gl.getUniformLocation(d, "sgViewTan"), tan * width / height, tan);
    gl.uniform2f(gl.getUniformLocation(d, "sgViewSize"), width, height);
    gl.uniform3fv(gl.getUniformLocation(d, "sgViewLightScale"), this.manifest.lighting.lightScale.rgb);
    gl.uniform1f(gl.getUniformLocation(d, "sgViewExposure"), state.exposure);
    gl.uniform1i(gl.getUniformLocation(d, "sgViewBackdropOn"), state.backdrop ? 1 : 0);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
  }
}

// ---------------------------------------------------------------------------------------------
// page

function controls(viewer, redraw) {
  const canvas = viewer.gl.canvas;
  const exposure = document.getElementById("exposure");
  exposure.value = state.exposure;
  const label = document.getElementById("exposure-value");
  const show = () => { label.textContent = `${Number(state.exposure).toFixed(1)} EV`; };
  show();
  exposure.addEventListener("input", () => { state.exposure = Number(exposure.value); show(); redraw(); });
  for (const name of ["diffuse", "specular", "ssdf", "occluders", "backdrop"]) {
    const box = document.getElementById(name);
    if (name === "occluders" && !viewer.view.maxOccluders) box.parentElement.hidden = true;  // a bake without spheres
    box.checked = state[name];
    box.addEventListener("change", () => { state[name] = box.checked; redraw(); });
  }
  let drag = null;
  canvas.addEventListener("pointerdown", (e) => { drag = [e.clientX, e.clientY]; canvas.setPointerCapture(e.pointerId); });
  canvas.addEventListener("pointerup", () => { drag = null; });
  canvas.addEventListener("pointermove", (e) => {
    if (!drag) return;
    state.yaw -= 0.01 * (e.clientX - drag[0]);
    state.pitch = Math.max(-1.5, Math.min(1.5, state.pitch - 0.01 * (e.clientY - drag[1])));
    drag = [e.clientX, e.clientY];
    redraw();
  });
  canvas.addEventListener("wheel", (e) => {
    e.preventDefault();
    state.zoom = Math.max(0.05, Math.min(20, state.zoom * Math.exp(0.001 * e.deltaY)));
    redraw();
  }, {passive: false});
  document.getElementById("reset").addEventListener("click", () => {
    Object.assign(state, {yaw: 0, pitch: 0, zoom: 1});
    redraw();
  });
}

// Test hooks: capture=1 writes the first frame (a PNG data URL) and the timings into the page;
// report=URL also POSTs them there as JSON (a headless browser's driver listens).
function capture(gl, timings) {
  // GL_SUBPIXEL_BITS: the rasterizer's vertex snapping, which decides pixels whose centre lies on a
  // silhouette (docs/viewer.md)
  const result = {image: gl.canvas.toDataURL("image/png"),
                  stats: {...timings, subpixelBits: gl.getParameter(gl.SUBPIXEL_BITS), problems}};
  document.getElementById("sgbake-capture").textContent = result.image;
  document.getElementById("sgbake-stats").textContent = JSON.stringify(result.stats);
  return send(result);
}

function send(result) {
  const target = params.get("report");
  if (!target) return Promise.resolve();
  return fetch(target, {method: "POST", headers: {"Content-Type": "application/json"}, body: JSON.stringify(result)});
}

async function main() {
  const start = performance.now();
  const canvas = document.getElementById("view");
  const fixed = params.has("width") && params.has("height");
  const fit = () => {
    canvas.width = fixed ? Number(params.get("width")) : Math.max(1, canvas.clientWidth);
    canvas.height = fixed ? Number(params.get("height")) : Math.max(1, canvas.clientHeight);
  };
  if (!fixed) canvas.classList.add("fill");
  fit();
  const gl = canvas.getContext("webgl2", {antialias: false, alpha: false, depth: false, preserveDrawingBuffer: true});
  if (!gl) throw new Error("this browser has no WebGL2");
  if (!gl.getExtension("EXT_color_buffer_float")) throw new Error("WebGL2 without EXT_color_buffer_float");
  gl.getExtension("OES_texture_float_linear");
  const view = await fetchOk("view.json", "json");
  const base = new URL(view.manifest, location.href);
  const manifest = await fetchOk(base.href, "json");
  const [vertex, fragment] = await Promise.all([fetchOk(view.shaders.vertex, "text"), fetchOk(view.shaders.fragment, "text")]);
  const fetched = performance.now();
  const programs = [link(gl, vertex, fragment, "sgbake"), link(gl, DISPLAY_VERTEX, DISPLAY_FRAGMENT, "display")];
  const compiled = performance.now();
  const textures = await loadTextures(gl, manifest, base);
  const meshes = await Promise.all(view.meshes.map((entry) => loadMesh(gl, programs[0], entry)));
  checkGl(gl, "upload");
  const viewer = new Viewer(gl, view, manifest, programs, textures, meshes);
  const loaded = performance.now();
  viewer.draw();
  // Chromium runs WebGL in its GPU process and finish() does not wait for it; reading a pixel back does
  gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, new Uint8Array(4));
  const drawn = performance.now();
  const timings = {loadMs: drawn - start, fetchMs: fetched - start, compileMs: compiled - fetched,
                   uploadMs: loaded - compiled, firstFrameMs: drawn - loaded, width: canvas.width, height: canvas.height};
  document.getElementById("status").textContent = `first frame in ${(timings.loadMs / 1000).toFixed(2)} s`;
  if (params.get("capture") === "1" || params.get("report")) await capture(gl, timings);
  let pending = false;
  const redraw = () => {
    if (pending) return;
    pending = true;
    requestAnimationFrame(() => { pending = false; viewer.draw(); });
  };
  controls(viewer, redraw);
  if (!fixed) window.addEventListener("resize", () => { fit(); redraw(); });
}

main().catch((error) => {
  report(String(error && error.message ? error.message : error) + (error && error.stack ? ` at ${error.stack.split("\n")[1] || ""}` : ""));
  const stats = document.getElementById("sgbake-stats");
  if (stats) stats.textContent = JSON.stringify({failed: true, problems});
  return send({image: null, stats: {failed: true, problems}});
});
