// The contact solve's iterations as one fused CPU kernel (an XLA FFI custom call).
//
// It computes what jaxcrush/dynamics/solver.py's APGD (per-point restart) and projected Jacobi
// compute with a fixed iteration count, in the same order of floating-point operations per
// row, but in one pass over the rows per iteration (the XLA:CPU program makes ~30-40, each a
// pass over memory: benchmarks/RESULTS.md, "Cost of a solver iteration"). Rows come in blocks
// of L = 8 (AoSoA: [block][channel][lane]), so that each SIMD lane reads its channels with
// unit stride; the layouts are written by jaxcrush/dynamics/kernel.py (``_face_channels``,
// ``_wall_channels``), which is their one home on the Python side.
//
// Per iteration: the cell velocities from the impulses' sum onto the cells (acc); every face
// block (its points' projected steps, the bond dashpot rows, APGD's extrapolation, and the
// face's impulse and angular impulses on p and q); every wall block; the sum onto the cells
// in the order of the XLA scatter (faces onto q, then onto p, then walls, rows ascending).
// The last iteration also writes the change of every row (the residual is computed by the
// caller).
//
// The rows' coefficients (geo) are stored as Geo: double, or float with JAXCRUSH_GEO32
// (Solver.coefficients = "float32": half the bytes per iteration where the rows stream from
// memory; every product and sum is still formed in double).
//
// Built with -ffp-contract=off (no fused multiply-adds: the XLA program has none) and
// -fno-trapping-math / -fno-math-errno (so that the branch-free selects and square roots
// vectorise); IEEE arithmetic otherwise.
#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

#if !defined(JAXCRUSH_MF) || !defined(JAXCRUSH_K) || !defined(JAXCRUSH_ND) || !defined(JAXCRUSH_MW) || \
    !defined(JAXCRUSH_COMP) || !defined(JAXCRUSH_GEO32)
#error "build with -DJAXCRUSH_MF=.. -DJAXCRUSH_K=.. -DJAXCRUSH_ND=.. -DJAXCRUSH_MW=.. -DJAXCRUSH_COMP=.. -DJAXCRUSH_GEO32=.."
#endif
#if JAXCRUSH_GEO32
#define JAXCRUSH_GEO_TYPE F32
#else
#define JAXCRUSH_GEO_TYPE F64
#endif

namespace {

constexpr int L = 8;  // rows per block: the SIMD lanes (two AVX2 vectors of doubles)
using Geo = ffi::NativeType<ffi::DataType::JAXCRUSH_GEO_TYPE>;

__attribute__((always_inline)) inline void cone(double xn, double xt, double xs, double mu, double &n0, double &n1, double &n2) {
  const double nt = std::sqrt(xt * xt + xs * xs);
  const bool pos = nt > 0;
  const bool inside = nt <= mu * xn;
  const bool polar = mu * nt <= -xn;
  const double side = (xn + mu * nt) / (1.0 + mu * mu);
  double scale = mu * side / (pos ? nt : 1.0);
  scale = pos ? scale : 0.0;
  scale = inside ? 1.0 : (polar ? 0.0 : scale);
  n0 = inside ? xn : (polar ? 0.0 : side);
  n1 = scale * xt;
  n2 = scale * xs;
}

// One point's projected step from its extrapolated impulse y and relative velocity u (un: its
// normal row's, with the bias and the compliance), onto {n >= 0} (M = 1) or the friction cone
// (M = 3), masked by live; then APGD's extrapolation with the per-point restart: n the new
// projected impulse, y the new extrapolated one (in place); p is the last projected impulse.
template <int M>
__attribute__((always_inline)) inline void point_step(double (&y)[M], const double (&p)[M], const double (&u)[M], double un, double r, double mu,
                       bool live, double beta, double (&n)[M]) {
  if (M == 3) {
    const double slip = std::sqrt(u[1] * u[1] + u[2] * u[2]);
    double n0, n1, n2;  // scalars: references into n would keep it in memory (no SIMD)
    cone(y[0] - r * (un + mu * slip), y[M - 2] - r * u[M - 2], y[M - 1] - r * u[M - 1], mu, n0, n1, n2);
    n[0] = n0;
    n[M - 2] = n1;
    n[M - 1] = n2;
  } else {
    const double x = y[0] - r * un;
    n[0] = x < 0.0 ? 0.0 : x;
  }
  double turn = 0.0;
#pragma GCC unroll 3
  for (int m = 0; m < M; ++m) {
    n[m] = live ? n[m] : 0.0;
    const double tm = (y[m] - n[m]) * (n[m] - p[m]);
    turn = m == 0 ? tm : turn + tm;
  }
  const double g = turn > 0 ? 0.0 : beta;
#pragma GCC unroll 3
  for (int m = 0; m < M; ++m) y[m] = n[m] + g * (n[m] - p[m]);
}

template <int MF, int K, int ND, bool COMP>
struct FaceLayout {
  static constexpr int FR = 0;
  static constexpr int ANG = 3 * MF;
  static constexpr int BIAS = ANG + 6 * MF * K;
  static constexpr int RHO = BIAS + K;
  static constexpr int ACT = RHO + K;
  static constexpr int CMP = ACT + K;
  static constexpr int MU = CMP + (COMP ? K : 0);
  static constexpr int DFR = MU + 1;
  static constexpr int DANG = DFR + 3 * ND;
  static constexpr int DRHO = DANG + 6 * ND;
  static constexpr int DDEC = DRHO + ND;
  static constexpr int DMASK = DDEC + ND;
  static constexpr int C = DMASK + (ND ? 1 : 0);
  static constexpr int ang(int s, int m, int i, int j) { return ANG + ((s * MF + m) * 3 + i) * K + j; }
};

template <int MW>
struct WallLayout {
  static constexpr int FR = 0, ANG = 3 * MW, BIAS = 6 * MW, SPEED = BIAS + 1, RHO = BIAS + 2, ACT = BIAS + 3,
                       MU = BIAS + 4, C = BIAS + 5;
};

struct Sizes {
  int64_t cells, face_blocks, wall_blocks;
};

// One iteration over the face blocks: the projected step of every face point and dashpot row
// from the velocities v, the APGD extrapolation, and each face's (impulse, angular impulses on
// p and q) of the new extrapolated iterate into vals [blocks][9][L].
template <int MF, int K, int ND, bool COMP, bool LAST>
void faces(const Sizes &S, const int32_t *__restrict__ p, const int32_t *__restrict__ q,
           const Geo *__restrict__ geo, const double *__restrict__ v, double beta, double *__restrict__ y,
           double *__restrict__ last, double *__restrict__ yd, double *__restrict__ lastd,
           double *__restrict__ dy, double *__restrict__ dyd, double *__restrict__ vals) {
  using F = FaceLayout<MF, K, ND, COMP>;
  for (int64_t blk = 0; blk < S.face_blocks; ++blk) {
    const Geo *__restrict__ G = geo + blk * F::C * L;
    double *__restrict__ Y = y + blk * MF * K * L;
    double *__restrict__ P = last + blk * MF * K * L;
    double *__restrict__ DY = dy + blk * MF * K * L;
    double *__restrict__ YD = yd + blk * ND * L;
    double *__restrict__ PD = lastd + blk * ND * L;
    double *__restrict__ DYD = dyd + blk * ND * L;
    double *__restrict__ V = vals + blk * 9 * L;
    const int32_t *__restrict__ pb = p + blk * L;
    const int32_t *__restrict__ qb = q + blk * L;
#pragma omp simd
    for (int l = 0; l < L; ++l) {
      const int64_t ip = 8 * int64_t(pb[l]), iq = 8 * int64_t(qb[l]);
      const double dv0 = v[iq] - v[ip], dv1 = v[iq + 1] - v[ip + 1], dv2 = v[iq + 2] - v[ip + 2];
      const double wq0 = v[iq + 3], wq1 = v[iq + 4], wq2 = v[iq + 5];
      const double wp0 = v[ip + 3], wp1 = v[ip + 4], wp2 = v[ip + 5];
      double e[MF][3], a[MF], s[MF], ap[3], aq[3];
#pragma GCC unroll 3
      for (int m = 0; m < MF; ++m) {
#pragma GCC unroll 3
        for (int i = 0; i < 3; ++i) e[m][i] = G[(F::FR + 3 * m + i) * L + l];
        a[m] = (e[m][0] * dv0 + e[m][1] * dv1) + e[m][2] * dv2;
      }
      const double mu = G[F::MU * L + l];
#pragma GCC unroll 16
      for (int j = 0; j < K; ++j) {
        double u[MF], yv[MF], nn[MF], pp[MF];
#pragma GCC unroll 3
        for (int m = 0; m < MF; ++m) {
          u[m] = a[m] + (((G[F::ang(1, m, 0, j) * L + l] * wq0 - G[F::ang(0, m, 0, j) * L + l] * wp0) +
                          (G[F::ang(1, m, 1, j) * L + l] * wq1 - G[F::ang(0, m, 1, j) * L + l] * wp1)) +
                         (G[F::ang(1, m, 2, j) * L + l] * wq2 - G[F::ang(0, m, 2, j) * L + l] * wp2));
          yv[m] = Y[(m * K + j) * L + l];
          pp[m] = P[(m * K + j) * L + l];
        }
        double un = u[0] + G[(F::BIAS + j) * L + l];
        if (COMP) un = un + G[(F::CMP + j) * L + l] * yv[0];
        point_step<MF>(yv, pp, u, un, G[(F::RHO + j) * L + l], mu, G[(F::ACT + j) * L + l] != 0.0, beta, nn);
#pragma GCC unroll 3
        for (int m = 0; m < MF; ++m) {
          if (LAST) DY[(m * K + j) * L + l] = nn[m] - pp[m];
          Y[(m * K + j) * L + l] = yv[m];
          P[(m * K + j) * L + l] = nn[m];
        }
#pragma GCC unroll 3
        for (int i = 0; i < 3; ++i) {
          double cpi = 0.0, cqi = 0.0;
#pragma GCC unroll 3
          for (int m = 0; m < MF; ++m) {
            cpi = m == 0 ? yv[m] * G[F::ang(0, m, i, j) * L + l] : cpi + yv[m] * G[F::ang(0, m, i, j) * L + l];
            cqi = m == 0 ? yv[m] * G[F::ang(1, m, i, j) * L + l] : cqi + yv[m] * G[F::ang(1, m, i, j) * L + l];
          }
          ap[i] = j == 0 ? cpi : ap[i] + cpi;
          aq[i] = j == 0 ? cqi : aq[i] + cqi;
        }
#pragma GCC unroll 3
        for (int m = 0; m < MF; ++m) s[m] = j == 0 ? yv[m] : s[m] + yv[m];
      }
      double lin[3];
#pragma GCC unroll 3
      for (int i = 0; i < 3; ++i) {
        double acc = 0.0;
#pragma GCC unroll 3
        for (int m = 0; m < MF; ++m) acc = m == 0 ? s[m] * e[m][i] : acc + s[m] * e[m][i];
        lin[i] = acc;
      }
      if (ND > 0) {
        constexpr int NDX = ND > 0 ? ND : 1;
        double nd[NDX], yd0[NDX], pd0[NDX];
        const bool live = G[F::DMASK * L + l] != 0.0;
        double turn = 0.0;
#pragma GCC unroll 3
        for (int m = 0; m < ND; ++m) {
          const Geo *__restrict__ fr = G + (F::DFR + 3 * m) * L + l;
          const Geo *__restrict__ gp = G + (F::DANG + 3 * m) * L + l;
          const Geo *__restrict__ gq = G + (F::DANG + 3 * ND + 3 * m) * L + l;
          const double u0 = (((fr[0] * dv0 + gq[0] * wq0) - gp[0] * wp0) + ((fr[L] * dv1 + gq[L] * wq1) - gp[L] * wp1)) +
                            ((fr[2 * L] * dv2 + gq[2 * L] * wq2) - gp[2 * L] * wp2);
          yd0[m] = YD[m * L + l];
          pd0[m] = PD[m * L + l];
          const double x = (yd0[m] - G[(F::DRHO + m) * L + l] * u0) - G[(F::DDEC + m) * L + l] * yd0[m];
          nd[m] = live ? x : 0.0;
          const double tm = (yd0[m] - nd[m]) * (nd[m] - pd0[m]);
          turn = m == 0 ? tm : turn + tm;
        }
        const double g = turn > 0 ? 0.0 : beta;
        double e3[3] = {0, 0, 0}, g3[3] = {0, 0, 0}, h3[3] = {0, 0, 0};
#pragma GCC unroll 3
        for (int m = 0; m < ND; ++m) {
          const double ym = nd[m] + g * (nd[m] - pd0[m]);
          if (LAST) DYD[m * L + l] = nd[m] - pd0[m];
          YD[m * L + l] = ym;
          PD[m * L + l] = nd[m];
          const double pm = live ? ym : 0.0;
#pragma GCC unroll 3
          for (int i = 0; i < 3; ++i) {
            const double fe = pm * G[(F::DFR + 3 * m + i) * L + l];
            const double fg = pm * G[(F::DANG + 3 * m + i) * L + l];
            const double fh = pm * G[(F::DANG + 3 * ND + 3 * m + i) * L + l];
            e3[i] = m == 0 ? fe : e3[i] + fe;
            g3[i] = m == 0 ? fg : g3[i] + fg;
            h3[i] = m == 0 ? fh : h3[i] + fh;
          }
        }
#pragma GCC unroll 3
        for (int i = 0; i < 3; ++i) {
          lin[i] += e3[i];
          ap[i] += g3[i];
          aq[i] += h3[i];
        }
      }
#pragma GCC unroll 3
      for (int i = 0; i < 3; ++i) {
        V[i * L + l] = lin[i];
        V[(3 + i) * L + l] = ap[i];
        V[(6 + i) * L + l] = aq[i];
      }
    }
  }
}

template <int MW, bool LAST>
void walls(const Sizes &S, const int32_t *__restrict__ wc, const Geo *__restrict__ geo,
           const double *__restrict__ v, double beta, double *__restrict__ y, double *__restrict__ last,
           double *__restrict__ dy, double *__restrict__ vals) {
  using W = WallLayout<MW>;
  for (int64_t blk = 0; blk < S.wall_blocks; ++blk) {
    const Geo *__restrict__ G = geo + blk * W::C * L;
    double *__restrict__ Y = y + blk * MW * L;
    double *__restrict__ P = last + blk * MW * L;
    double *__restrict__ DY = dy + blk * MW * L;
    double *__restrict__ V = vals + blk * 6 * L;
    const int32_t *__restrict__ cb = wc + blk * L;
#pragma omp simd
    for (int l = 0; l < L; ++l) {
      const int64_t ic = 8 * int64_t(cb[l]);
      const double vc[6] = {v[ic], v[ic + 1], v[ic + 2], v[ic + 3], v[ic + 4], v[ic + 5]};
      double u[MW], yv[MW], nn[MW], pp[MW];
#pragma GCC unroll 3
      for (int m = 0; m < MW; ++m) {
        const Geo *__restrict__ fr = G + (W::FR + 3 * m) * L + l;
        const Geo *__restrict__ an = G + (W::ANG + 3 * m) * L + l;
        u[m] = ((fr[0] * vc[0] + an[0] * vc[3]) + (fr[L] * vc[1] + an[L] * vc[4])) + (fr[2 * L] * vc[2] + an[2 * L] * vc[5]);
        yv[m] = Y[m * L + l];
        pp[m] = P[m * L + l];
      }
      u[0] = u[0] - G[W::SPEED * L + l];
      const double un = u[0] + G[W::BIAS * L + l];
      point_step<MW>(yv, pp, u, un, G[W::RHO * L + l], G[W::MU * L + l], G[W::ACT * L + l] != 0.0, beta, nn);
#pragma GCC unroll 3
      for (int m = 0; m < MW; ++m) {
        if (LAST) DY[m * L + l] = nn[m] - pp[m];
        Y[m * L + l] = yv[m];
        P[m * L + l] = nn[m];
      }
#pragma GCC unroll 3
      for (int i = 0; i < 3; ++i) {
        double lin = 0.0, an = 0.0;
#pragma GCC unroll 3
        for (int m = 0; m < MW; ++m) {
          const double fl = yv[m] * G[(W::FR + 3 * m + i) * L + l];
          const double fa = yv[m] * G[(W::ANG + 3 * m + i) * L + l];
          lin = m == 0 ? fl : lin + fl;
          an = m == 0 ? fa : an + fa;
        }
        V[i * L + l] = lin;
        V[(3 + i) * L + l] = an;
      }
    }
  }
}

// acc = H^T y: the faces' values onto q (+) then p (-), then the walls', in the order of the
// XLA scatter (rows ascending), so that every cell sums its terms in the same order.
void scatter(const Sizes &S, const int32_t *__restrict__ p, const int32_t *__restrict__ q,
             const int32_t *__restrict__ wc, const double *__restrict__ vals, const double *__restrict__ wvals,
             double *__restrict__ acc) {
  std::memset(acc, 0, sizeof(double) * 8 * S.cells);
  const int64_t nf = S.face_blocks * L, nw = S.wall_blocks * L;
  for (int64_t f = 0; f < nf; ++f) {
    const double *V = vals + (f / L) * 9 * L + f % L;
    double *a = acc + 8 * int64_t(q[f]);
    a[0] += V[0]; a[1] += V[L]; a[2] += V[2 * L];
    a[3] += V[6 * L]; a[4] += V[7 * L]; a[5] += V[8 * L];
  }
  for (int64_t f = 0; f < nf; ++f) {
    const double *V = vals + (f / L) * 9 * L + f % L;
    double *a = acc + 8 * int64_t(p[f]);
    a[0] -= V[0]; a[1] -= V[L]; a[2] -= V[2 * L];
    a[3] -= V[3 * L]; a[4] -= V[4 * L]; a[5] -= V[5 * L];
  }
  for (int64_t w = 0; w < nw; ++w) {
    const double *V = wvals + (w / L) * 6 * L + w % L;
    double *a = acc + 8 * int64_t(wc[w]);
    for (int i = 0; i < 6; ++i) a[i] += V[i * L];
  }
}

// v = v_free + M^-1 acc; cell rows [16]: v_free (6), 1 / mass, inverse inertia (9, row-major).
void velocities(const Sizes &S, const double *__restrict__ cell, const double *__restrict__ acc,
                double *__restrict__ v) {
#pragma omp simd
  for (int64_t c = 0; c < S.cells; ++c) {
    const double *C = cell + 16 * c;
    const double *a = acc + 8 * c;
    double *o = v + 8 * c;
    const double im = C[6];
    o[0] = C[0] + a[0] * im;
    o[1] = C[1] + a[1] * im;
    o[2] = C[2] + a[2] * im;
    o[3] = C[3] + ((C[7] * a[3] + C[8] * a[4]) + C[9] * a[5]);
    o[4] = C[4] + ((C[10] * a[3] + C[11] * a[4]) + C[12] * a[5]);
    o[5] = C[5] + ((C[13] * a[3] + C[14] * a[4]) + C[15] * a[5]);
  }
}

template <int MF, int K, int ND, int MW, bool COMP>
void solve(const Sizes &S, int64_t iters, bool apgd, const int32_t *p, const int32_t *q, const int32_t *wc,
           const double *cell, const double *v0, const Geo *fgeo, const Geo *wgeo, const double *yf0,
           const double *yd0, const double *yw0, double *pf, double *pd, double *pw, double *df, double *dd,
           double *dw) {
  const int64_t nf = S.face_blocks * L, nw = S.wall_blocks * L;
  std::memcpy(pf, yf0, sizeof(double) * MF * K * nf);
  std::memcpy(pd, yd0, sizeof(double) * ND * nf);
  std::memcpy(pw, yw0, sizeof(double) * MW * nw);
  std::vector<double> yf(yf0, yf0 + MF * K * nf), yd(yd0, yd0 + ND * nf), yw(yw0, yw0 + MW * nw);
  std::vector<double> v(v0, v0 + 8 * S.cells), acc(8 * S.cells), vals(9 * nf), wvals(6 * nw);
  std::memset(df, 0, sizeof(double) * MF * K * nf);
  std::memset(dd, 0, sizeof(double) * ND * nf);
  std::memset(dw, 0, sizeof(double) * MW * nw);
  double t = 1.0;
  for (int64_t it = 0; it < iters; ++it) {
    if (it > 0) velocities(S, cell, acc.data(), v.data());
    const double t_next = 0.5 * (1.0 + std::sqrt(1.0 + 4.0 * t * t));
    const double beta = apgd ? (t - 1.0) / t_next : 0.0;
    t = t_next;
    if (it == iters - 1) {
      faces<MF, K, ND, COMP, true>(S, p, q, fgeo, v.data(), beta, yf.data(), pf, yd.data(), pd, df, dd, vals.data());
      walls<MW, true>(S, wc, wgeo, v.data(), beta, yw.data(), pw, dw, wvals.data());
    } else {
      faces<MF, K, ND, COMP, false>(S, p, q, fgeo, v.data(), beta, yf.data(), pf, yd.data(), pd, df, dd, vals.data());
      walls<MW, false>(S, wc, wgeo, v.data(), beta, yw.data(), pw, dw, wvals.data());
      scatter(S, p, q, wc, vals.data(), wvals.data(), acc.data());
    }
  }
}

}  // namespace

// One variant per build (kernel.py compiles each variant a scene uses, on first use):
// JAXCRUSH_MF frame rows per face point (1 frictionless, 3 frictional), JAXCRUSH_K points per
// face, JAXCRUSH_ND dashpot rows per bond (0 without implicit dashpots), JAXCRUSH_MW rows per
// wall point, JAXCRUSH_COMP compliant face contacts (0 or 1), JAXCRUSH_GEO32 the coefficients
// stored as float (0 or 1).
constexpr int MF = JAXCRUSH_MF, K = JAXCRUSH_K, ND = JAXCRUSH_ND, MW = JAXCRUSH_MW;
constexpr bool COMP = JAXCRUSH_COMP != 0;

namespace {

// The leading (vmapped) dimensions of a buffer beyond its own rank, and the offset of member
// ``index`` (row-major over the result's leading dimensions) in it: a leading dimension of 1 is
// shared by every member (vmap_method="expand_dims").
struct Members {
  std::vector<int64_t> dims;
  int64_t count = 1;
};

template <typename B>
int64_t member_offset(const B &buf, int base_rank, const Members &members, int64_t index) {
  const auto d = buf.dimensions();
  const int lead = int(d.size()) - base_rank;
  int64_t inner = 1;
  for (int i = lead; i < int(d.size()); ++i) inner *= d[i];
  int64_t offset = 0, stride = inner;
  for (int i = lead - 1; i >= 0; --i) {
    const int64_t k = index % members.dims[i];
    index /= members.dims[i];
    if (d[i] != 1) offset += k * stride;
    stride *= d[i];
  }
  return offset;
}

ffi::Error Solve(ffi::Buffer<ffi::S32> p, ffi::Buffer<ffi::S32> q, ffi::Buffer<ffi::S32> wc,
                 ffi::Buffer<ffi::F64> cell, ffi::Buffer<ffi::F64> v0, ffi::Buffer<ffi::JAXCRUSH_GEO_TYPE> fgeo,
                 ffi::Buffer<ffi::JAXCRUSH_GEO_TYPE> wgeo, ffi::Buffer<ffi::F64> yf0, ffi::Buffer<ffi::F64> yd0,
                 ffi::Buffer<ffi::F64> yw0, int64_t iters, int64_t apgd, ffi::ResultBuffer<ffi::F64> pf, ffi::ResultBuffer<ffi::F64> pd,
                 ffi::ResultBuffer<ffi::F64> pw, ffi::ResultBuffer<ffi::F64> df, ffi::ResultBuffer<ffi::F64> dd,
                 ffi::ResultBuffer<ffi::F64> dw) {
  if (iters < 1) return ffi::Error::InvalidArgument("jaxcrush_contact_solve: iters must be >= 1");
  const auto out = pf->dimensions();
  if (out.size() < 3) return ffi::Error::InvalidArgument("jaxcrush_contact_solve: face impulses need rank >= 3");
  Members members;
  for (size_t i = 0; i + 3 < out.size(); ++i) {
    members.dims.push_back(out[i]);
    members.count *= out[i];
  }
  const auto cd = cell.dimensions(), fd = fgeo.dimensions(), wd = wgeo.dimensions();
  const Sizes S{cd[cd.size() - 2], fd[fd.size() - 3], wd[wd.size() - 3]};
  const int64_t nf = S.face_blocks * L, nw = S.wall_blocks * L;
  for (int64_t m = 0; m < members.count; ++m) {
    solve<MF, K, ND, MW, COMP>(S, iters, apgd != 0, p.typed_data() + member_offset(p, 1, members, m),
       q.typed_data() + member_offset(q, 1, members, m), wc.typed_data() + member_offset(wc, 1, members, m),
       cell.typed_data() + member_offset(cell, 2, members, m), v0.typed_data() + member_offset(v0, 2, members, m),
       fgeo.typed_data() + member_offset(fgeo, 3, members, m), wgeo.typed_data() + member_offset(wgeo, 3, members, m),
       yf0.typed_data() + member_offset(yf0, 3, members, m), yd0.typed_data() + member_offset(yd0, 3, members, m),
       yw0.typed_data() + member_offset(yw0, 3, members, m), pf->typed_data() + m * MF * K * nf,
       pd->typed_data() + m * ND * nf, pw->typed_data() + m * MW * nw, df->typed_data() + m * MF * K * nf,
       dd->typed_data() + m * ND * nf, dw->typed_data() + m * MW * nw);
  }
  return ffi::Error::Success();
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxcrushContactSolve, Solve,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::Buffer<ffi::S32>>()
                                  .Arg<ffi::Buffer<ffi::S32>>()
                                  .Arg<ffi::Buffer<ffi::S32>>()
                                  .Arg<ffi::Buffer<ffi::F64>>()
                                  .Arg<ffi::Buffer<ffi::F64>>()
                                  .Arg<ffi::Buffer<ffi::JAXCRUSH_GEO_TYPE>>()
                                  .Arg<ffi::Buffer<ffi::JAXCRUSH_GEO_TYPE>>()
                                  .Arg<ffi::Buffer<ffi::F64>>()
                                  .Arg<ffi::Buffer<ffi::F64>>()
                                  .Arg<ffi::Buffer<ffi::F64>>()
                                  .Attr<int64_t>("iters")
                                  .Attr<int64_t>("apgd")
                                  .Ret<ffi::Buffer<ffi::F64>>()
                                  .Ret<ffi::Buffer<ffi::F64>>()
                                  .Ret<ffi::Buffer<ffi::F64>>()
                                  .Ret<ffi::Buffer<ffi::F64>>()
                                  .Ret<ffi::Buffer<ffi::F64>>()
                                  .Ret<ffi::Buffer<ffi::F64>>());
