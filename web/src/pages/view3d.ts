// The zone viewer's 3D view (three.js, loaded only when asked for): the zone's highest geometry
// (its height map product) as a terrain coloured by the baked light just above it, and the probe
// as a sphere that can be dragged over it (or clicked to): the probe fields and value follow.
import * as THREE from "three";
import { OrbitControls } from "three/examples/jsm/controls/OrbitControls.js";
import { type Texture, sampleUVL } from "../sampler";

export interface View3D {
  setProbe(x: number, y: number, z: number): void;
  dispose(): void;
}

export function mount3d(el: HTMLElement, t: Texture, height: Texture | null, colourAt: (x: number, y: number, z: number) => number[],
  onPick: (x: number, z: number) => void): View3D {
  const { x0, z0, x1, z1 } = t.bounds;
  const size = Math.max(x1 - x0, z1 - z0), cx = (x0 + x1) / 2, cz = (z0 + z1) / 2;
  const width = Math.min(640, Math.max(280, el.clientWidth || 640)), heightPx = Math.round(width * 0.62);
  const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  renderer.setSize(width, heightPx);
  renderer.setClearColor(0xf4f6f8);
  const canvas = renderer.domElement;
  canvas.setAttribute("role", "img");
  canvas.setAttribute("aria-label", "3D view of the zone's highest geometry coloured by the baked light; drag the red probe or click the ground to move it, drag elsewhere to turn the view");
  el.replaceChildren(canvas);

  const scene = new THREE.Scene();
  const camera = new THREE.PerspectiveCamera(45, width / heightPx, size / 1000, size * 20);
  camera.position.set(cx + size * 0.15, size * 0.75, cz + size * 0.95);
  const controls = new OrbitControls(camera, canvas);
  controls.target.set(cx, 0, cz);

  // terrain: the height map (highest geometry per texel; 0 where it has none), at most 128 cells a side
  const n = Math.max(2, Math.min(128, height ? height.levels[0].size : 64));
  const ground = (x: number, z: number) => (height ? sampleUVL(height, (x - x0) / (x1 - x0), (z - z0) / (z1 - z0), 0)[0] : 0);
  const pos = new Float32Array((n + 1) * (n + 1) * 3), col = new Float32Array((n + 1) * (n + 1) * 3);
  for (let j = 0; j <= n; j++) for (let i = 0; i <= n; i++) {
    const x = x0 + (i / n) * (x1 - x0), z = z0 + (j / n) * (z1 - z0), y = ground(x, z);
    const k = (j * (n + 1) + i) * 3;
    pos.set([x, y, z], k);
    const c = colourAt(x, y + 0.05, z);
    col.set([c[0] / 255, c[1] / 255, c[2] / 255], k);
  }
  const index: number[] = [];
  for (let j = 0; j < n; j++) for (let i = 0; i < n; i++) {
    const a = j * (n + 1) + i, b = a + 1, c = a + n + 1, d = c + 1;
    index.push(a, c, b, b, c, d);
  }
  const geom = new THREE.BufferGeometry();
  geom.setAttribute("position", new THREE.BufferAttribute(pos, 3));
  geom.setAttribute("color", new THREE.BufferAttribute(col, 3));
  geom.setIndex(index);
  geom.computeVertexNormals();
  // the baked light as the colour, shaded by a fixed light from the south-west so the shapes read
  const terrain = new THREE.Mesh(geom, new THREE.MeshLambertMaterial({ vertexColors: true, side: THREE.DoubleSide }));
  scene.add(terrain, new THREE.AmbientLight(0xffffff, 0.55));
  const sun = new THREE.DirectionalLight(0xffffff, 0.9);
  sun.position.set(cx - size, size * 1.5, cz + size * 0.5);
  scene.add(sun);
  const probe = new THREE.Mesh(new THREE.SphereGeometry(size / 70, 16, 12), new THREE.MeshBasicMaterial({ color: 0xd00000 }));
  scene.add(probe);

  const render = () => {
    renderer.render(scene, camera);
    el.dataset.ready = "1";
  };
  controls.addEventListener("change", render);

  const ray = new THREE.Raycaster(), ndc = new THREE.Vector2();
  const hit = (e: PointerEvent, what: THREE.Object3D) => {
    const r = canvas.getBoundingClientRect();
    ndc.set(((e.clientX - r.left) / r.width) * 2 - 1, -((e.clientY - r.top) / r.height) * 2 + 1);
    ray.setFromCamera(ndc, camera);
    return ray.intersectObject(what, false)[0] ?? null;
  };
  let dragging = false, down: { x: number; y: number } | null = null;
  canvas.addEventListener("pointerdown", (e) => {
    down = { x: e.clientX, y: e.clientY };
    if (hit(e, probe)) {
      dragging = true;
      controls.enabled = false;
      canvas.setPointerCapture(e.pointerId);
    }
  });
  canvas.addEventListener("pointermove", (e) => {
    if (!dragging) return;
    const h = hit(e, terrain);
    if (h) onPick(h.point.x, h.point.z);
  });
  canvas.addEventListener("pointerup", (e) => {
    const click = down && Math.hypot(e.clientX - down.x, e.clientY - down.y) < 4;
    if (dragging || click) {
      const h = hit(e, terrain);
      if (h) onPick(h.point.x, h.point.z);
    }
    dragging = false;
    controls.enabled = true;
    down = null;
  });
  render();
  return {
    setProbe(x, y, z) {
      probe.position.set(x, y, z);
      el.dataset.probe = `${x.toFixed(3)} ${y.toFixed(3)} ${z.toFixed(3)}`;
      render();
    },
    dispose() {
      controls.dispose();
      geom.dispose();
      renderer.dispose();
    },
  };
}
