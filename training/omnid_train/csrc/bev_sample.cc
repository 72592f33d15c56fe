// The BEV encoder's deformable sampling, fused (omnid_train/bev.py, deformable_sample): for every
// (sample n, head h, query q) the attention-weighted sum of bilinear reads of its views' value
// maps, and the exact gradients with respect to the value maps, the sampling locations and the
// weights. Same arithmetic as grid_sample (align_corners=False, zeros outside the map) followed by
// the weighted sum, without the (N, V, H, dh, Q, A P) tensor of samples. Loaded with ctypes; plain
// C++ and OpenMP, no PyTorch headers. Layouts (all float32, contiguous):
//   table [n][views][heads][hf * wf][dh]   the value maps, channels last per head
//   loc   [n][heads][nq][k][2]             normalized (u, v), k = view * per_view + i
//   w     [n][heads][nq][k]                attention weights
//   out   [n][heads][nq][dh]
#include <cmath>
#include <cstdint>
#include <cstring>

namespace {

struct Shape {
  int64_t n, views, heads, hf, wf, dh, nq, k, per_view;
};

struct Corner {
  int64_t row;  // -1: outside the map
  float bw, dbx, dby;
};

// The four corners of (u, v) in the map of one (n, view, head): their rows relative to the plane,
// bilinear weights, and the weights' derivatives with respect to the pixel coordinates.
inline void Corners(const Shape& s, float u, float v, Corner c[4]) {
  const float px = u * static_cast<float>(s.wf) - 0.5f;
  const float py = v * static_cast<float>(s.hf) - 0.5f;
  const float x0f = std::floor(px), y0f = std::floor(py);
  // Far outside the map (or not a number): every corner reads zero, and the integer conversion
  // below stays defined.
  if (!(x0f >= -1.0f && x0f <= static_cast<float>(s.wf) && y0f >= -1.0f &&
        y0f <= static_cast<float>(s.hf))) {
    for (int i = 0; i < 4; ++i) c[i] = Corner{-1, 0.0f, 0.0f, 0.0f};
    return;
  }
  const float fx = px - x0f, fy = py - y0f;
  const int64_t x0 = static_cast<int64_t>(x0f), y0 = static_cast<int64_t>(y0f);
  for (int i = 0; i < 4; ++i) {
    const int dx = i & 1, dy = i >> 1;
    const int64_t x = x0 + dx, y = y0 + dy;
    const float wx = dx ? fx : 1.0f - fx, wy = dy ? fy : 1.0f - fy;
    const bool inside = x >= 0 && x < s.wf && y >= 0 && y < s.hf;
    c[i].row = inside ? y * s.wf + x : -1;
    c[i].bw = wx * wy;
    c[i].dbx = (dx ? 1.0f : -1.0f) * wy;
    c[i].dby = (dy ? 1.0f : -1.0f) * wx;
  }
}

inline const float* Plane(const Shape& s, const float* table, int64_t n, int64_t view, int64_t h) {
  return table + ((n * s.views + view) * s.heads + h) * s.hf * s.wf * s.dh;
}

}  // namespace

extern "C" {

void omnid_bev_sample_forward(const float* table, const float* loc, const float* w, float* out,
                              int64_t n, int64_t views, int64_t heads, int64_t hf, int64_t wf,
                              int64_t dh, int64_t nq, int64_t k, int threads) {
  const Shape s{n, views, heads, hf, wf, dh, nq, k, k / views};
#pragma omp parallel for num_threads(threads) schedule(static)
  for (int64_t bag = 0; bag < n * heads * nq; ++bag) {
    const int64_t ni = bag / (heads * nq), h = (bag / nq) % heads;
    float* o = out + bag * dh;
    std::memset(o, 0, sizeof(float) * static_cast<size_t>(dh));
    for (int64_t e = 0; e < k; ++e) {
      const float we = w[bag * k + e];
      if (we == 0.0f) continue;
      Corner c[4];
      Corners(s, loc[(bag * k + e) * 2], loc[(bag * k + e) * 2 + 1], c);
      const float* plane = Plane(s, table, ni, e / s.per_view, h);
      for (const Corner& cc : c) {
        if (cc.row < 0) continue;
        const float a = we * cc.bw;
        const float* r = plane + cc.row * dh;
        for (int64_t d = 0; d < dh; ++d) o[d] += a * r[d];
      }
    }
  }
}

// gout [n][heads][nq][dh] -> gtable (accumulated into; zero it first), gloc, gw (overwritten).
void omnid_bev_sample_backward(const float* table, const float* loc, const float* w,
                               const float* gout, float* gtable, float* gloc, float* gw, int64_t n,
                               int64_t views, int64_t heads, int64_t hf, int64_t wf, int64_t dh,
                               int64_t nq, int64_t k, int threads) {
  const Shape s{n, views, heads, hf, wf, dh, nq, k, k / views};
  // One sample's maps are written by one thread only: parallel over samples.
#pragma omp parallel for num_threads(threads) schedule(static)
  for (int64_t ni = 0; ni < n; ++ni) {
    for (int64_t h = 0; h < heads; ++h) {
      for (int64_t q = 0; q < nq; ++q) {
        const int64_t bag = (ni * heads + h) * nq + q;
        const float* g = gout + bag * dh;
        for (int64_t e = 0; e < k; ++e) {
          const int64_t idx = bag * k + e;
          const float we = w[idx];
          Corner c[4];
          Corners(s, loc[idx * 2], loc[idx * 2 + 1], c);
          const int64_t view = e / s.per_view;
          const float* plane = Plane(s, table, ni, view, h);
          float* gplane = gtable + (plane - table);
          float gsum = 0.0f, gx = 0.0f, gy = 0.0f;
          for (const Corner& cc : c) {
            if (cc.row < 0) continue;
            const float* r = plane + cc.row * dh;
            float* gr = gplane + cc.row * dh;
            float dot = 0.0f;
            const float a = we * cc.bw;
            for (int64_t d = 0; d < dh; ++d) {
              dot += r[d] * g[d];
              gr[d] += a * g[d];
            }
            gsum += cc.bw * dot;
            gx += cc.dbx * dot;
            gy += cc.dby * dot;
          }
          gw[idx] = gsum;
          gloc[idx * 2] = we * gx * static_cast<float>(wf);
          gloc[idx * 2 + 1] = we * gy * static_cast<float>(hf);
        }
      }
    }
  }
}

}  // extern "C"
