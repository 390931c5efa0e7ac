// Drawing a dynsurf character with three.js: the scene (lights, ground grid, shadow), the
// data-to-three axis conversion, and GPU decoding of the character's shape.
//
// Decoders (character.decoder, see character.js):
//  - "skin": linear blend skinning in the vertex shader. Per frame the page computes the K
//    affine bones A_k = [L_k | t_k] = bones(z) on the CPU (K*12 floats) and uploads them as a
//    3 x K RGBA float texture (one texel per matrix row); the shader forms
//    v = sum_j w_j A_{index_j} [rest; 1] and skins the rest normal with the blended L.
//  - "linear" (PCA): three.js morph targets, mean + sum_i z_i basis_i, with the latent as the
//    morph weights; normals come from screen-space derivatives (flat shading), since a linear
//    basis of positions carries no normals.
// Either way the per-frame JavaScript work is the latent (player.step), bones(z) or the
// morph weights, and a small upload: no loop over vertices.
//
// World placement is the Python Player's `RootState.place`, v_world = R(yaw) v + position in
// the data's coordinates; the scene root then turns the data's up axis into three.js's +Y.

import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";
import { LATENT_YAWS } from "./blend.js";
import { decodeCentred } from "./character.js";

const AXES = "xyz";
// (h1 index, h2 index, h2 sign) per up axis: dynsurf.synth.root_motion._HORIZONTAL
const HORIZONTAL = { y: [0, 2, -1], z: [0, 1, 1], x: [1, 2, 1] };

/** World unit vectors [h1, h2, up] of the ground plane (root_motion.ground_basis). */
export function groundBasis(upAxis) {
  const [i1, i2, sign] = HORIZONTAL[upAxis];
  const h1 = [0, 0, 0], h2 = [0, 0, 0], up = [0, 0, 0];
  h1[i1] = 1;
  h2[i2] = sign;
  up[AXES.indexOf(upAxis)] = 1;
  return [h1, h2, up];
}

/** Rotation taking data coordinates (up axis `upAxis`) to three.js's +Y up
 *  (dynsurf.view.render.to_y_up), as a Matrix4. */
export function toYUp(upAxis) {
  const m = new THREE.Matrix4();
  if (upAxis === "z") m.set(1, 0, 0, 0, 0, 0, 1, 0, 0, -1, 0, 0, 0, 0, 0, 1);
  else if (upAxis === "x") m.set(0, -1, 0, 0, 1, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1);
  else if (upAxis !== "y") throw new Error(`up axis must be x, y or z, got ${upAxis}`);
  return m;
}

/** Write the placement [R(yaw) | position] (root_motion.yaw_matrix) into `m` (Matrix4). */
export function placement(m, upAxis, yaw, position, offset) {
  const [h1, h2, up] = groundBasis(upAxis);
  const c = Math.cos(yaw), s = Math.sin(yaw);
  const r = (i, j) => up[i] * up[j] + c * (h1[i] * h1[j] + h2[i] * h2[j])
    + s * (h2[i] * h1[j] - h1[i] * h2[j]);
  const p = offset ? [0, 1, 2].map((i) => position[i] + offset[i]) : position;
  /* eslint-disable @stylistic/indent -- the matrix's rows, aligned */
  m.set(r(0, 0), r(0, 1), r(0, 2), p[0],
        r(1, 0), r(1, 1), r(1, 2), p[1],
        r(2, 0), r(2, 1), r(2, 2), p[2],
        0, 0, 0, 1);
  /* eslint-enable @stylistic/indent */
  return m;
}

/** "#rrggbb" colours of a frame: its motion's, or the source and target mixed by the blend
 *  weight during a blend (dynsurf.palette.frame_colour). */
const SRC = new THREE.Color(), DST = new THREE.Color();
const SRC_RGB = { r: 0, g: 0, b: 0 }, DST_RGB = { r: 0, g: 0, b: 0 };

export function frameColour(frame, colours, out) {
  const grey = "#a0a0a0";
  if (frame.state === "blend") {
    const a = Math.min(1, Math.max(0, frame.blendWeight));
    // mix the sRGB values like the Python viewer (three.js keeps colours in linear light)
    SRC.set(colours[frame.sourceMotion] || grey).getRGB(SRC_RGB, THREE.SRGBColorSpace);
    DST.set(colours[frame.targetMotion] || grey).getRGB(DST_RGB, THREE.SRGBColorSpace);
    return out.setRGB((1 - a) * SRC_RGB.r + a * DST_RGB.r, (1 - a) * SRC_RGB.g + a * DST_RGB.g,
      (1 - a) * SRC_RGB.b + a * DST_RGB.b, THREE.SRGBColorSpace);
  }
  return out.set(colours[frame.motion] || grey);
}

// -------------------------------------------------------------------------- the scene

export class Stage {
  /** The renderer, camera, lights and ground for a character `size` tall standing at
   *  `groundHeight` on the data's up axis. */
  constructor(container, { upAxis, groundHeight, size, shadows = true }) {
    this.upAxis = upAxis;
    this.size = size;
    this.groundY = groundHeight; // to_y_up maps the up axis onto +Y exactly
    const renderer = new THREE.WebGLRenderer({ antialias: true });
    renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
    renderer.setSize(container.clientWidth, container.clientHeight);
    renderer.shadowMap.enabled = shadows;
    renderer.shadowMap.type = THREE.PCFShadowMap;
    container.appendChild(renderer.domElement);
    this.renderer = renderer;

    const scene = new THREE.Scene();
    scene.background = new THREE.Color("#f2f2f0");
    scene.fog = new THREE.Fog("#f2f2f0", size * 12, size * 40);
    this.scene = scene;
    // the character lives in data coordinates under this root
    this.dataRoot = new THREE.Group();
    this.dataRoot.matrixAutoUpdate = false;
    this.dataRoot.matrix.copy(toYUp(upAxis));
    this.toYUp = this.dataRoot.matrix.clone();
    this.fromYUp = this.toYUp.clone().invert();
    scene.add(this.dataRoot);

    const camera = new THREE.PerspectiveCamera(35, container.clientWidth / container.clientHeight,
      size * 0.01, size * 200);
    const look = new THREE.Vector3(0, this.groundY + 0.5 * size, 0);
    camera.position.copy(look).add(new THREE.Vector3(2.2 * size, 0.9 * size, 2.2 * size));
    this.camera = camera;
    const controls = new OrbitControls(camera, renderer.domElement);
    controls.target.copy(look);
    controls.enableDamping = false;
    controls.update();
    this.controls = controls;

    scene.add(new THREE.HemisphereLight("#ffffff", "#8a8270", 1.4));
    const sun = new THREE.DirectionalLight("#ffffff", 2.2);
    sun.castShadow = true;
    sun.shadow.mapSize.set(1024, 1024);
    const ext = 2.5 * size;
    Object.assign(sun.shadow.camera, { left: -ext, right: ext, top: ext, bottom: -ext,
      near: size * 0.1, far: size * 12 });
    sun.shadow.bias = -0.0005;
    sun.shadow.normalBias = 0.01 * size;
    this.sunOffset = new THREE.Vector3(1.5 * size, 4 * size, 2.0 * size);
    scene.add(sun, sun.target);
    this.sun = sun;

    // ground: a lit, shadow-catching floor with a grid of round cells (a quarter of the
    // character's height, sections of four) drawn in its fragment shader (antialiased with
    // screen-space derivatives; GL line primitives that cross the near plane get dropped by
    // some software GLs). The floor follows the camera; the grid stays put in the world.
    const cell = roundCell(size / 4);
    // Lambert: a matte floor looks the same as a rough PBR one at a fraction of the cost per
    // pixel, and the floor covers most of the screen (twice the frame rate on software GL)
    const floorMaterial = new THREE.MeshLambertMaterial({ color: "#e6e6e2" });
    floorMaterial.onBeforeCompile = (shader) => {
      shader.uniforms.dsCell = { value: cell };
      shader.uniforms.dsFade = { value: 25 * size };
      shader.vertexShader = shader.vertexShader
        .replace("#include <common>", "#include <common>\nvarying vec2 vDsGround;")
        .replace("#include <begin_vertex>",
          "#include <begin_vertex>\nvDsGround = (modelMatrix * vec4(transformed, 1.0)).xz;");
      shader.fragmentShader = shader.fragmentShader
        .replace("#include <common>", `#include <common>
varying vec2 vDsGround;
uniform float dsCell;
uniform float dsFade;
float dsLine(vec2 p, float width) {
  vec2 g = abs(fract(p - 0.5) - 0.5) / max(fwidth(p), vec2(1e-6));
  return 1.0 - min(min(g.x, g.y) / width, 1.0);
}`)
        .replace("#include <color_fragment>", `#include <color_fragment>
float dsNear = 1.0 - smoothstep(0.3 * dsFade, dsFade, length(vDsGround - cameraPosition.xz));
float dsGrid = max(0.45 * dsLine(vDsGround / dsCell, 1.0), dsLine(vDsGround / (4.0 * dsCell), 1.4));
diffuseColor.rgb = mix(diffuseColor.rgb, vec3(0.5, 0.5, 0.49), dsGrid * dsNear);`);
    };
    floorMaterial.customProgramCacheKey = () => "dynsurf-floor";
    const extent = size * 200;
    const floor = new THREE.Mesh(new THREE.PlaneGeometry(extent, extent), floorMaterial);
    floor.rotation.x = -Math.PI / 2;
    floor.position.y = this.groundY;
    floor.receiveShadow = true;
    this.floor = floor;
    scene.add(floor);
    this.cell = cell;

    this.pathGroup = new THREE.Group();
    scene.add(this.pathGroup);
    this.raycaster = new THREE.Raycaster();
    this._resize = () => this.resize(container);
    window.addEventListener("resize", this._resize);
    this.setFocus(new THREE.Vector3(0, 0, 0));
  }

  resize(container) {
    const w = container.clientWidth, h = container.clientHeight;
    this.renderer.setSize(w, h);
    this._project(w, h);
  }

  /** Keep `px` CSS pixels on the right of the canvas out of the framing (the control panel
   *  covers them): the camera's centre of view moves to the middle of the free part, so
   *  what the camera looks at (the followed character) is drawn there, not under the panel.
   *  An off-centre projection (setViewOffset), so clicks and projections stay exact. */
  setInset(px) {
    this.inset = Math.max(0, px);
    const c = this.renderer.domElement;
    this._project(c.clientWidth, c.clientHeight);
  }

  _project(w, h) {
    const inset = this.inset || 0;
    // a panel wider than half the canvas (a phone) is not framed around: it covers anyway
    const p = inset < 0.5 * w ? inset : 0;
    this.camera.aspect = (w + p) / h;
    if (p > 0) this.camera.setViewOffset(w + p, h, p, 0, w, h);
    else this.camera.clearViewOffset();
    this.camera.updateProjectionMatrix();
  }

  /** Move the camera `factor` times further from what it looks at. */
  zoom(factor) {
    const off = this.camera.position.clone().sub(this.controls.target).multiplyScalar(factor);
    this.camera.position.copy(this.controls.target).add(off);
    this.scene.fog.near *= factor;
    this.scene.fog.far *= factor;
    const ext = 2.5 * this.size * factor;
    Object.assign(this.sun.shadow.camera, { left: -ext, right: ext, top: ext, bottom: -ext,
      far: this.size * 12 * factor });
    this.sun.shadow.camera.updateProjectionMatrix();
    this.sunOffset.multiplyScalar(Math.max(1, factor / 2));
    this.controls.update();
  }

  /** A data-coordinate point [x, y, z] in three.js world coordinates (Vector3). */
  toWorld(p, out = new THREE.Vector3()) {
    return out.set(p[0], p[1], p[2]).applyMatrix4(this.toYUp);
  }

  /** Keep the sun, its shadow and the floor around `focus` (three.js coordinates). */
  setFocus(focus) {
    this.sun.target.position.set(focus.x, this.groundY, focus.z);
    this.sun.position.copy(this.sun.target.position).add(this.sunOffset);
    this.floor.position.x = focus.x;
    this.floor.position.z = focus.z;
  }

  /** Slide camera and orbit target by `delta` (three.js coordinates): following keeps the
   *  user's own orbit and zoom. */
  pan(delta) {
    this.camera.position.add(delta);
    this.controls.target.add(delta);
  }

  /** Where a click at client pixel (x, y) meets the ground, as ground-plane coordinates
   *  [a, b] of the data (root_motion.to_ground), or null. */
  groundHit(clientX, clientY) {
    const rect = this.renderer.domElement.getBoundingClientRect();
    const ndc = new THREE.Vector2(((clientX - rect.left) / rect.width) * 2 - 1,
      -((clientY - rect.top) / rect.height) * 2 + 1);
    this.raycaster.setFromCamera(ndc, this.camera);
    const plane = new THREE.Plane(new THREE.Vector3(0, 1, 0), -this.groundY);
    const hit = this.raycaster.ray.intersectPlane(plane, new THREE.Vector3());
    if (!hit) return null;
    const d = hit.applyMatrix4(this.fromYUp);
    const [h1, h2] = groundBasis(this.upAxis);
    const p = [d.x, d.y, d.z];
    return [p[0] * h1[0] + p[1] * h1[1] + p[2] * h1[2], p[0] * h2[0] + p[1] * h2[1] + p[2] * h2[2]];
  }

  /** Draw ground points [[a, b], ...] as markers joined by a line. */
  drawPath(points) {
    for (const c of [...this.pathGroup.children]) {
      this.pathGroup.remove(c);
      c.geometry.dispose();
      c.material.dispose();
    }
    if (!points.length) return;
    const [h1, h2] = groundBasis(this.upAxis);
    const lift = this.groundY + 0.01 * this.size;
    const world = points.map(([a, b]) => {
      const p = [0, 1, 2].map((i) => a * h1[i] + b * h2[i]);
      const w = this.toWorld(p);
      w.y = lift;
      return w;
    });
    const mat = new THREE.MeshBasicMaterial({ color: "#282828" });
    for (const w of world) {
      const dot = new THREE.Mesh(new THREE.SphereGeometry(0.03 * this.size, 12, 8), mat.clone());
      dot.position.copy(w);
      this.pathGroup.add(dot);
    }
    if (world.length >= 2) {
      const line = new THREE.Line(new THREE.BufferGeometry().setFromPoints(world),
        new THREE.LineBasicMaterial({ color: "#282828" }));
      this.pathGroup.add(line);
    }
    mat.dispose();
  }

  render() {
    this.renderer.render(this.scene, this.camera);
  }

  /** The GL that draws (WEBGL_debug_renderer_info), e.g. "SwiftShader" in headless Chromium. */
  glName() {
    const gl = this.renderer.getContext();
    const ext = gl.getExtension("WEBGL_debug_renderer_info");
    const vendor = ext ? gl.getParameter(ext.UNMASKED_VENDOR_WEBGL) : gl.getParameter(gl.VENDOR);
    const name = ext ? gl.getParameter(ext.UNMASKED_RENDERER_WEBGL) : gl.getParameter(gl.RENDERER);
    return `${vendor} / ${name}`;
  }
}

function roundCell(raw) {
  const p = 10 ** Math.floor(Math.log10(raw));
  let best = p;
  for (const m of [1, 2, 5, 10]) if (Math.abs(m * p - raw) < Math.abs(best - raw)) best = m * p;
  return best;
}

// -------------------------------------------------------------------------- decoding

/** The geometry every instance of a character shares (faces, and the rest pose with
 *  skinning attributes, or the mean with the PCA basis as morph targets). */
export function characterGeometry(character) {
  const dec = character.decoder;
  const n = character.numVertices;
  const g = new THREE.BufferGeometry();
  g.setIndex(new THREE.BufferAttribute(character.faces, 1));
  if (dec.kind === "skin") {
    g.setAttribute("position", new THREE.BufferAttribute(dec.rest, 3));
    g.computeVertexNormals(); // rest normals; the shader turns them with the bones
    const J = dec.influences;
    const groups = Math.ceil(J / 4);
    for (let gi = 0; gi < groups; gi++) {
      // J influences -> ceil(J/4) vec4 attributes (padding: bone 0 with weight 0)
      const idx = new Float32Array(n * 4), w = new Float32Array(n * 4);
      for (let i = 0; i < n; i++) {
        for (let c = 0; c < 4; c++) {
          const j = gi * 4 + c;
          if (j < J) {
            idx[i * 4 + c] = dec.index[i * J + j];
            w[i * 4 + c] = dec.weight[i * J + j];
          }
        }
      }
      g.setAttribute(`dsIndex${gi}`, new THREE.BufferAttribute(idx, 4));
      g.setAttribute(`dsWeight${gi}`, new THREE.BufferAttribute(w, 4));
    }
  } else if (dec.kind === "linear") {
    g.setAttribute("position", new THREE.BufferAttribute(dec.mean, 3));
    const d = character.latentDim;
    const targets = [];
    for (let k = 0; k < d; k++) {
      targets.push(new THREE.BufferAttribute(dec.basis.subarray(k * n * 3, (k + 1) * n * 3), 3));
    }
    g.morphAttributes.position = targets;
    g.morphTargetsRelative = true; // position = mean + sum_k z_k basis_k
  } else {
    throw new Error(`unknown decoder kind ${dec.kind}`);
  }
  return g;
}

function skinHeader(groups) {
  let s = "\nuniform highp sampler2D dsBones;\n";
  for (let gi = 0; gi < groups; gi++) s += `attribute vec4 dsIndex${gi};\nattribute vec4 dsWeight${gi};\n`;
  // the weighted sum of the bones' rows: one 3x4 affine matrix per vertex
  s += "void dsRows(out vec4 r0, out vec4 r1, out vec4 r2) {\n"
    + "  r0 = vec4(0.0); r1 = vec4(0.0); r2 = vec4(0.0);\n";
  for (let gi = 0; gi < groups; gi++) {
    for (let c = 0; c < 4; c++) {
      const comp = "xyzw"[c];
      s += `  { int k = int(dsIndex${gi}.${comp} + 0.5); float w = dsWeight${gi}.${comp};\n`
        + "    r0 += w * texelFetch(dsBones, ivec2(0, k), 0);\n"
        + "    r1 += w * texelFetch(dsBones, ivec2(1, k), 0);\n"
        + "    r2 += w * texelFetch(dsBones, ivec2(2, k), 0); }\n";
    }
  }
  return s + "}\n";
}

const SKIN_POSITION = "vec3 transformed = vec3(dot(dsR0, vec4(position, 1.0)), "
  + "dot(dsR1, vec4(position, 1.0)), dot(dsR2, vec4(position, 1.0)));\n";

/** Patch a built-in material's vertex shader to skin from the bone texture. */
function skinMaterial(material, boneTexture, groups, withNormal) {
  material.onBeforeCompile = (shader) => {
    shader.uniforms.dsBones = { value: boneTexture };
    let vs = shader.vertexShader.replace("#include <common>", `#include <common>\n${skinHeader(groups)}`);
    const rows = "vec4 dsR0, dsR1, dsR2;\ndsRows(dsR0, dsR1, dsR2);\n";
    if (withNormal) {
      vs = vs.replace("#include <beginnormal_vertex>", rows
        + "vec3 objectNormal = vec3(dot(dsR0.xyz, normal), dot(dsR1.xyz, normal), dot(dsR2.xyz, normal));\n"
        + "#ifdef USE_TANGENT\nvec3 objectTangent = vec3(tangent.xyz);\n#endif\n");
      vs = vs.replace("#include <begin_vertex>", SKIN_POSITION);
    } else {
      vs = vs.replace("#include <begin_vertex>", rows + SKIN_POSITION);
    }
    shader.vertexShader = vs;
  };
  material.customProgramCacheKey = () => `dynsurf-skin-${groups}-${withNormal}`;
  return material;
}

/** One drawn character: a mesh (with its own bones texture or morph weights and colour)
 *  placed in data coordinates under `stage.dataRoot`. */
export class CharacterMesh {
  constructor(stage, character, geometry, offset = [0, 0, 0]) {
    this.character = character;
    this.offset = offset;
    const dec = character.decoder;
    this.kind = dec.kind;
    const material = new THREE.MeshStandardMaterial({ color: "#a0a0a0", roughness: 0.55,
      metalness: 0.0, flatShading: dec.kind === "linear", side: THREE.DoubleSide });
    let mesh;
    if (dec.kind === "skin") {
      const K = dec.numBones;
      this.bones = new Float32Array(K * 12);
      this.texture = new THREE.DataTexture(this.bones, 3, K, THREE.RGBAFormat, THREE.FloatType);
      this.texture.minFilter = this.texture.magFilter = THREE.NearestFilter;
      this.texture.generateMipmaps = false;
      this.texture.needsUpdate = true;
      const groups = Math.ceil(dec.influences / 4);
      skinMaterial(material, this.texture, groups, true);
      mesh = new THREE.Mesh(geometry, material);
      mesh.customDepthMaterial = skinMaterial(
        new THREE.MeshDepthMaterial({ depthPacking: THREE.RGBADepthPacking }),
        this.texture, groups, false);
    } else {
      mesh = new THREE.Mesh(geometry, material);
      mesh.updateMorphTargets();
    }
    mesh.castShadow = true;
    mesh.frustumCulled = false; // the rest pose's bounds do not follow the decoded shape
    mesh.matrixAutoUpdate = false;
    this.mesh = mesh;
    this.material = material;
    this.upAxis = character.upAxis;
    stage.dataRoot.add(mesh);
  }

  /** Show `frame` (from Player.step): shape from its latent on the GPU, placement, colour. */
  show(frame) {
    const dec = this.character.decoder;
    if (this.kind === "skin") {
      dec.bones(frame.latent, this.bones);
      this.texture.needsUpdate = true;
    } else if (LATENT_YAWS.has(frame.latent)) {
      // a turning family member's frames turned back (docs/steering.md): no single latent
      // makes this mix, so it is decoded on the CPU into this mesh's own positions
      if (!this._cpuGeometry) {
        const shared = this.mesh.geometry, g = new THREE.BufferGeometry();
        g.setIndex(shared.index);
        g.setAttribute("position", new THREE.BufferAttribute(
          new Float32Array(this.character.numVertices * 3), 3));
        g.morphAttributes.position = shared.morphAttributes.position;
        g.morphTargetsRelative = true;
        this._sharedGeometry = shared;
        this._cpuGeometry = g;
      }
      const pos = this._cpuGeometry.getAttribute("position");
      decodeCentred(this.character, frame.latent, pos.array);
      pos.needsUpdate = true;
      this._cpuGeometry.computeVertexNormals();
      this.mesh.geometry = this._cpuGeometry;
      this.mesh.morphTargetInfluences.fill(0);
    } else {
      if (this._sharedGeometry) this.mesh.geometry = this._sharedGeometry;
      const w = this.mesh.morphTargetInfluences;
      const z = frame.latent;
      for (let k = 0; k < w.length; k++) w[k] = z[k];
    }
    placement(this.mesh.matrix, this.upAxis, frame.yaw, frame.position, this.offset);
    this.mesh.matrixWorldNeedsUpdate = true;
    frameColour(frame, this.character.colors, this.material.color);
  }
}
