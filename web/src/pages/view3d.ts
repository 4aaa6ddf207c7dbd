// The zone viewer's 3D view (three.js, loaded only when asked for): the zone's own meshes (the
// glTF / GLB / OBJ files the bake baked, from the blob store: GET /api/v1/bakes/{id}/geometry),
// each vertex coloured by the baked light just above it, a horizontal plane at the probe's
// height showing the map as drawn (the light and its overlays), and the probe as a sphere to
// drag over the meshes (or click onto them): the probe fields and value follow.
import * as THREE from "three";
import { OrbitControls } from "three/examples/jsm/controls/OrbitControls.js";
import { GLTFLoader } from "three/examples/jsm/loaders/GLTFLoader.js";
import { OBJLoader } from "three/examples/jsm/loaders/OBJLoader.js";
import { api, token } from "../api/client";
import type { Texture } from "../sampler";

export interface View3D {
  setProbe(x: number, y: number, z: number): void;
  /** the map as drawn (light and overlays) on the plane at height y */
  setPlane(map: HTMLCanvasElement, y: number, opacity: number): void;
  dispose(): void;
}

export interface ZoneFile { path: string; sha256: string }

const dirOf = (p: string) => (p.includes("/") ? p.slice(0, p.lastIndexOf("/") + 1) : "");

function normalise(path: string): string {
  const out: string[] = [];
  for (const part of path.split("/")) {
    if (part === "..") out.pop();
    else if (part && part !== ".") out.push(part);
  }
  return out.join("/");
}

/** The zone's meshes: each file from the blob store with the generated client; a glTF's
 *  buffers and images resolve against the bake's other inputs (their blobs, same header). */
export async function loadMeshes(meshes: ZoneFile[], files: ZoneFile[]): Promise<THREE.Object3D[]> {
  const byPath = new Map(files.map((f) => [f.path, f.sha256]));
  const out: THREE.Object3D[] = [];
  for (const m of meshes) {
    const r = await api.GET("/api/v1/blobs/{sha256}", { params: { path: { sha256: m.sha256 } }, parseAs: "arrayBuffer" });
    if (!r.data) throw new Error(`${m.path}: HTTP ${r.response.status}`);
    const buf = r.data as ArrayBuffer;
    if (m.path.toLowerCase().endsWith(".obj")) {
      out.push(new OBJLoader().parse(new TextDecoder().decode(buf)));
      continue;
    }
    const manager = new THREE.LoadingManager();
    const base = `${window.location.origin}/zone/`;
    manager.setURLModifier((url) => {  // a relative resource of the glTF -> its blob
      if (!url.startsWith(base)) return url;
      const sha = byPath.get(normalise(decodeURIComponent(url.slice(base.length))));
      return sha ? `${window.location.origin}/api/v1/blobs/${sha}` : url;
    });
    const loader = new GLTFLoader(manager);
    loader.setRequestHeader({ Authorization: `Bearer ${token.get()}` });
    const gltf = await loader.parseAsync(buf, base + dirOf(m.path));
    out.push(gltf.scene);
  }
  return out;
}

export function mount3d(el: HTMLElement, t: Texture, meshes: THREE.Object3D[],
  colourAt: (x: number, y: number, z: number) => number[], onPick: (x: number, z: number) => void): View3D {
  const { x0, z0, x1, z1 } = t.bounds;
  const size = Math.max(x1 - x0, z1 - z0), cx = (x0 + x1) / 2, cz = (z0 + z1) / 2;
  const width = Math.min(640, Math.max(280, el.clientWidth || 640)), heightPx = Math.round(width * 0.62);
  const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  renderer.setSize(width, heightPx, false);  // the CSS sizes the canvas (100 % of its box at most): 400 px wide works
  renderer.setClearColor(0xf4f6f8);
  const canvas = renderer.domElement;
  canvas.className = "view3d";
  canvas.setAttribute("role", "img");
  canvas.setAttribute("aria-label", "3D view of the zone's meshes coloured by the baked light, with the map at the probe's height as a plane; drag the red probe over the meshes or click them to move it, drag elsewhere to turn the view");
  el.replaceChildren(canvas);

  const scene = new THREE.Scene();
  const camera = new THREE.PerspectiveCamera(45, width / heightPx, size / 1000, size * 20);
  camera.position.set(cx + size * 0.15, size * 0.75, cz + size * 0.95);
  const controls = new OrbitControls(camera, canvas);
  controls.target.set(cx, 0, cz);

  // the meshes, each vertex coloured by the light just above it (the baked light on the geometry)
  const world = new THREE.Group();
  const geoms: THREE.BufferGeometry[] = [];
  let vertices = 0;
  for (const m of meshes) world.add(m);
  world.updateMatrixWorld(true);
  const v = new THREE.Vector3();
  world.traverse((o) => {
    const mesh = o as THREE.Mesh;
    if (!mesh.isMesh) return;
    const g = mesh.geometry as THREE.BufferGeometry;
    const pos = g.getAttribute("position");
    if (!pos) return;
    const col = new Float32Array(pos.count * 3);
    for (let i = 0; i < pos.count; i++) {
      v.fromBufferAttribute(pos, i).applyMatrix4(mesh.matrixWorld);
      const c = colourAt(v.x, v.y + 0.05, v.z);
      col.set([c[0] / 255, c[1] / 255, c[2] / 255], i * 3);
    }
    vertices += pos.count;
    g.setAttribute("color", new THREE.BufferAttribute(col, 3));
    if (!g.getAttribute("normal")) g.computeVertexNormals();
    mesh.material = new THREE.MeshLambertMaterial({ vertexColors: true, side: THREE.DoubleSide });
    geoms.push(g);
  });
  el.dataset.meshes = String(meshes.length);
  el.dataset.vertices = String(vertices);
  scene.add(world, new THREE.AmbientLight(0xffffff, 0.55));
  const sun = new THREE.DirectionalLight(0xffffff, 0.9);  // a fixed light from the south-west: shapes read
  sun.position.set(cx - size, size * 1.5, cz + size * 0.5);
  scene.add(sun);
  // the map plane (u along x, v along z: row 0 of the map at z0)
  let planeTex: THREE.CanvasTexture | null = null;  // a new one each time: a texture's size is fixed once uploaded
  const planeMat = new THREE.MeshBasicMaterial({ transparent: true, opacity: 0.6, side: THREE.DoubleSide,
    depthWrite: false });
  const planeGeom = new THREE.PlaneGeometry(x1 - x0, z1 - z0);
  planeGeom.rotateX(-Math.PI / 2);  // facing +y; the canvas's top row (the map's row 0) at z0, its left at x0
  const plane = new THREE.Mesh(planeGeom, planeMat);
  plane.position.set(cx, 0, cz);
  plane.visible = false;  // until the map is drawn on it
  scene.add(plane);
  const probe = new THREE.Mesh(new THREE.SphereGeometry(size / 70, 16, 12), new THREE.MeshBasicMaterial({ color: 0xd00000 }));
  scene.add(probe);

  const render = () => {
    renderer.render(scene, camera);
    el.dataset.ready = "1";
  };
  controls.addEventListener("change", render);

  const ray = new THREE.Raycaster(), ndc = new THREE.Vector2();
  const hit = (e: PointerEvent, what: THREE.Object3D[]) => {
    const r = canvas.getBoundingClientRect();
    ndc.set(((e.clientX - r.left) / r.width) * 2 - 1, -((e.clientY - r.top) / r.height) * 2 + 1);
    ray.setFromCamera(ndc, camera);
    return ray.intersectObjects(what, true)[0] ?? null;
  };
  const ground = [world, plane];  // where a drag may put the probe: the meshes, else the plane
  let dragging = false, down: { x: number; y: number } | null = null;
  canvas.addEventListener("pointerdown", (e) => {
    down = { x: e.clientX, y: e.clientY };
    if (hit(e, [probe])) {
      dragging = true;
      controls.enabled = false;
      canvas.setPointerCapture(e.pointerId);
    }
  });
  canvas.addEventListener("pointermove", (e) => {
    if (!dragging) return;
    const h = hit(e, ground);
    if (h) onPick(h.point.x, h.point.z);
  });
  canvas.addEventListener("pointerup", (e) => {
    const click = down && Math.hypot(e.clientX - down.x, e.clientY - down.y) < 4;
    if (dragging || click) {
      const h = hit(e, ground);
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
    setPlane(map, y, opacity) {
      planeTex?.dispose();
      planeTex = new THREE.CanvasTexture(map);
      planeTex.colorSpace = THREE.SRGBColorSpace;
      planeTex.magFilter = THREE.NearestFilter;
      planeMat.map = planeTex;
      planeMat.needsUpdate = true;
      planeMat.opacity = opacity;
      plane.visible = opacity > 0;
      plane.position.y = y;
      el.dataset.plane = `${y} ${opacity}`;
      render();
    },
    dispose() {
      controls.dispose();
      for (const g of geoms) g.dispose();
      planeGeom.dispose();
      planeTex?.dispose();
      planeMat.dispose();
      renderer.dispose();
    },
  };
}
