// Plays a gltfbake VAT folder (--format vat, float16 or float32 EXR) with three.js: a vertex
// shader fetches each vertex's position at its TEXCOORD_1 texel, offset by the frame's rows.
//
// index.html?vat=URL              play the animation (URL: the folder holding vat.json)
// index.html?vat=URL&readback=1   for the tests: run the same fetch for every frame into a float
//                                 render target, one pixel per vertex, and POST the positions
//                                 read back to ./result as JSON {key: [F * V * 3 numbers]}
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import { EXRLoader } from "three/addons/loaders/EXRLoader.js";

const params = new URLSearchParams(location.search);
const base = params.get("vat").replace(/\/?$/, "/");

// The fetch every VAT shader does.  three.js's EXRLoader stores an image's rows bottom-up (the
// OpenGL convention) while glTF's texture coordinates, and TEXCOORD_1, count v from the top
// row: hence 1.0 - v.
const FETCH = /* glsl */ `
uniform sampler2D positions;
uniform float frame;          // 0 .. frames - 1
uniform float rowsOverHeight; // rows_per_frame / height
vec3 vatPosition(vec2 texcoord1) {
  vec2 uv = texcoord1 + vec2(0.0, frame * rowsOverHeight);
  return texture(positions, vec2(uv.x, 1.0 - uv.y)).xyz;
}`;

const PLAY_VERTEX = /* glsl */ `
precision highp float;
in vec3 position;
in vec2 uv1;
uniform mat4 modelViewMatrix, projectionMatrix;
out vec3 vView;
${FETCH}
void main() {
  vec4 view = modelViewMatrix * vec4(vatPosition(uv1), 1.0);
  vView = view.xyz;
  gl_Position = projectionMatrix * view;
}`;

const PLAY_FRAGMENT = /* glsl */ `
precision highp float;
in vec3 vView;
out vec4 colour;
void main() {
  vec3 n = normalize(cross(dFdx(vView), dFdy(vView)));  // flat shading from the fetched positions
  colour = vec4(vec3(0.25 + 0.75 * abs(n.z)), 1.0);
}`;

const READ_VERTEX = /* glsl */ `
precision highp float;
in vec3 position;
in vec2 uv1;
uniform vec2 target;          // render-target size: vertex i is drawn at pixel (i % w, i / w)
out vec3 vPosition;
${FETCH}
void main() {
  vPosition = vatPosition(uv1);
  float id = float(gl_VertexID);
  vec2 pixel = vec2(mod(id, target.x), floor(id / target.x)) + 0.5;
  gl_Position = vec4(pixel / target * 2.0 - 1.0, 0.0, 1.0);
  gl_PointSize = 1.0;
}`;

const READ_FRAGMENT = /* glsl */ `
precision highp float;
in vec3 vPosition;
out vec4 colour;
void main() { colour = vec4(vPosition, 1.0); }`;

function vatTexture(url) {
  return new Promise((resolve, reject) => {
    const loader = new EXRLoader();
    loader.setDataType(THREE.FloatType);
    loader.load(url, (tex) => {
      tex.magFilter = tex.minFilter = THREE.NearestFilter;  // one texel per vertex: never blend
      tex.generateMipmaps = false;
      tex.colorSpace = THREE.NoColorSpace;
      tex.needsUpdate = true;
      resolve(tex);
    }, undefined, reject);
  });
}

function material(vertex, fragment, tex, entry, extra = {}) {
  return new THREE.RawShaderMaterial({
    glslVersion: THREE.GLSL3, vertexShader: vertex, fragmentShader: fragment,
    uniforms: { positions: { value: tex }, frame: { value: 0 },
                rowsOverHeight: { value: entry.rows_per_frame / entry.height }, ...extra },
  });
}

async function main() {
  const meta = await (await fetch(base + "vat.json")).json();
  if (meta.encoding === "png16") throw new Error("this player reads the EXR encodings (float16, float32)");
  const gltf = await new GLTFLoader().loadAsync(base + meta.mesh);
  const renderer = new THREE.WebGLRenderer({ antialias: false });
  renderer.setSize(512, 512);
  document.body.appendChild(renderer.domElement);
  const prims = [];
  for (const entry of meta.primitives) {
    const node = await gltf.parser.getDependency("node", entry.glb_node);
    let mesh = null;
    node.traverse((o) => { if (o.isMesh && !mesh) mesh = o; });
    prims.push({ entry, geometry: mesh.geometry, tex: await vatTexture(base + entry.position_texture) });
  }
  if (params.get("readback")) {
    const out = {};
    for (const { entry, geometry, tex } of prims) {
      const w = Math.min(4096, entry.vertices), h = Math.ceil(entry.vertices / w);
      const rt = new THREE.WebGLRenderTarget(w, h, { type: THREE.FloatType, format: THREE.RGBAFormat,
        minFilter: THREE.NearestFilter, magFilter: THREE.NearestFilter, depthBuffer: false });
      const points = geometry.clone();
      points.setIndex(null);  // each vertex once, gl_VertexID = its index
      const mat = material(READ_VERTEX, READ_FRAGMENT, tex, entry, { target: { value: new THREE.Vector2(w, h) } });
      const scene = new THREE.Scene();
      const obj = new THREE.Points(points, mat);
      obj.frustumCulled = false;
      scene.add(obj);
      const camera = new THREE.Camera();
      const pixels = new Float32Array(w * h * 4);
      const values = [];
      for (let f = 0; f < meta.frames; f++) {
        mat.uniforms.frame.value = f;
        renderer.setRenderTarget(rt);
        renderer.setClearColor(0x000000, 0);
        renderer.clear();
        renderer.render(scene, camera);
        renderer.readRenderTargetPixels(rt, 0, 0, w, h, pixels);
        for (let v = 0; v < entry.vertices; v++) values.push(pixels[4 * v], pixels[4 * v + 1], pixels[4 * v + 2]);
      }
      renderer.setRenderTarget(null);
      out[entry.key] = values;
    }
    await fetch("result", { method: "POST", body: JSON.stringify(out) });
    return;
  }
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0x202020);
  const box = new THREE.Box3();
  for (const p of prims) {
    p.mesh = new THREE.Mesh(p.geometry, material(PLAY_VERTEX, PLAY_FRAGMENT, p.tex, p.entry));
    p.mesh.frustumCulled = false;  // the bounding box is the first frame's; the texture moves it
    scene.add(p.mesh);
    const lo = new THREE.Vector3(...p.entry.bounds.min);
    box.union(new THREE.Box3(lo, lo.clone().add(new THREE.Vector3(...p.entry.bounds.size))));
  }
  const camera = new THREE.PerspectiveCamera(40, 1, 0.01, 1e6);
  const centre = box.getCenter(new THREE.Vector3()), radius = box.getSize(new THREE.Vector3()).length() / 2;
  camera.position.copy(centre).add(new THREE.Vector3(0, 0, radius * 3));
  camera.lookAt(centre);
  const start = performance.now();
  renderer.setAnimationLoop(() => {
    const t = (performance.now() - start) / 1000;
    const frame = Math.floor(t * meta.fps) % meta.frames;
    for (const p of prims) p.mesh.material.uniforms.frame.value = frame;
    renderer.render(scene, camera);
  });
}

main().catch(async (err) => {
  document.body.textContent = String(err);
  if (params.get("readback")) await fetch("result", { method: "POST", body: JSON.stringify({ error: String(err) }) });
});
