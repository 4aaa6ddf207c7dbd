// The runtime sampler of bakefarm.sampler (scheduler/bakefarm/sampler.py) and engine/, in
// float64 over the texture's float32 texels: world (x, y, z) -> (u, v, lod) -> trilinear.
//   u = (x - x0) / (x1 - x0), v = (z - z0) / (z1 - z0); row 0 is z0, column 0 is x0
//   lod piecewise linear in y between the level heights, clamped to [0, N-1]
//   lerp between levels floor(lod) and floor(lod) + 1 (never past N-1); bilinear within a
//   level, texel centres at (i + 0.5) / size, clamp to edge.
export interface Texture {
  channels: string[];
  bounds: { x0: number; z0: number; x1: number; z1: number };
  heights: number[];
  levels: { size: number; texels: Float32Array }[];
}

export function decodeLevel(b64: string): Float32Array {
  const bin = atob(b64);
  const bytes = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
  return new Float32Array(bytes.buffer);  // little-endian, as every browser's platform is
}

export function lodFromHeight(y: number, h: number[]): number {
  const n = h.length;
  if (n <= 1) return 0;
  const yc = Math.min(Math.max(y, h[0]), h[n - 1]);
  let k = 0;  // searchsorted(h, yc, side="right") - 1, clipped to [0, n - 2]
  while (k + 1 < n && h[k + 1] <= yc) k++;
  k = Math.min(Math.max(k, 0), n - 2);
  const lod = k + (yc - h[k]) / (h[k + 1] - h[k]);
  return Math.min(Math.max(lod, 0), n - 1);
}

function bilinear(t: Texture, k: number, u: number, v: number, out: number[], w: number) {
  const { size, texels } = t.levels[k];
  const c = t.channels.length;
  const fx = u * size - 0.5, fy = v * size - 0.5;
  const x0 = Math.floor(fx), y0 = Math.floor(fy);
  const tx = fx - x0, ty = fy - y0;
  const cl = (i: number) => Math.min(Math.max(i, 0), size - 1);
  const xa = cl(x0), xb = cl(x0 + 1), ya = cl(y0), yb = cl(y0 + 1);
  for (let ch = 0; ch < c; ch++) {
    const top = texels[(ya * size + xa) * c + ch] * (1 - tx) + texels[(ya * size + xb) * c + ch] * tx;
    const bot = texels[(yb * size + xa) * c + ch] * (1 - tx) + texels[(yb * size + xb) * c + ch] * tx;
    out[ch] += w * (top * (1 - ty) + bot * ty);
  }
}

export function sampleUVL(t: Texture, u: number, v: number, lod: number): number[] {
  const n = t.levels.length;
  lod = Math.min(Math.max(lod, 0), n - 1);
  const l0 = Math.min(Math.floor(lod), n - 1), l1 = Math.min(l0 + 1, n - 1);
  const f = lod - l0;
  const out = new Array<number>(t.channels.length).fill(0);
  bilinear(t, l0, u, v, out, 1 - f);
  if (f > 0) bilinear(t, l1, u, v, out, f);
  return out;
}

export function lodOf(t: Texture, y: number): number {
  return t.levels.length === 1 ? 0 : lodFromHeight(y, t.heights);
}

export function sample(t: Texture, x: number, y: number, z: number): { value: number[]; lod: number } {
  const { x0, z0, x1, z1 } = t.bounds;
  const lod = lodOf(t, y);
  return { value: sampleUVL(t, (x - x0) / (x1 - x0), (z - z0) / (z1 - z0), lod), lod };
}
