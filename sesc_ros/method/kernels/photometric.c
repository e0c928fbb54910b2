/* The photometric error 0.85 (1 - SSIM) / 2 + 0.15 |x - y| and its gradient with respect to x, fused
 * (kernels/__init__.py builds it, kernels/photometric.py calls it; losses/photometric.py has the
 * definition and the torch code).
 *
 * Why: in torch the SSIM is two dozen elementwise passes over the step's largest tensors (a polish step's
 * spatial batch is 144 x 9 x 83 x 80 floats, 34 MB a pass), and on a CPU those passes are memory-bound.
 * Here one thread takes one image at a time, every 3x3 window sum is formed from rows that sit in cache,
 * and the backward's per-pixel gradients of the window sums live in a buffer of one image (L2-sized).
 *
 * Layout: x (the prediction) contiguous float32 (B, C, H, W), err (B, 1, H, W); H, W >= 2. The target y and
 * its 3x3 means mu_y and yy (of y and y^2, reflection-padded) share one layout: image b's channel c, row i,
 * column j is at [y_off[b] + c y_plane + i y_row + j], so that a pair reads its target's rows (and band of
 * columns) in place instead of a copy per pair. The arithmetic follows the torch path's order (separable
 * window sums: rows, then columns); float rounding may still differ. */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "parallel.h"

#define SSIM_C1 (0.01f * 0.01f)
#define SSIM_C2 (0.03f * 0.03f)

typedef struct {
    const float *x, *y, *mu_y, *yy, *g;
    const int64_t *y_off;
    int64_t y_plane, y_row;
    float *out;
    int64_t B, C, H, W;
} job_t;

static inline int64_t reflect(int64_t i, int64_t n) { return i < 0 ? -i : (i >= n ? 2 * n - 2 - i : i); }

/* o[j] = (a[j] b[j] + c[j] d[j]) + e[j] f[j]: one column of three rows' products (a window's vertical sum). */
static void column_sum(const float *restrict a, const float *restrict b, const float *restrict c,
                       const float *restrict d, const float *restrict e, const float *restrict f,
                       float *restrict o, int64_t n) {
    for (int64_t j = 0; j < n; j++) o[j] = (a[j] * b[j] + c[j] * d[j]) + e[j] * f[j];
}

static void column_sum1(const float *restrict a, const float *restrict c, const float *restrict e,
                        float *restrict o, int64_t n) {
    for (int64_t j = 0; j < n; j++) o[j] = (a[j] + c[j]) + e[j];
}

/* o[j] = (s[j-1] + s[j] + s[j+1]) / 9 with the ends reflected (a window's horizontal sum, as a mean). */
static void row_mean(const float *restrict s, float *restrict o, int64_t n) {
    o[0] = ((s[1] + s[0]) + s[1]) / 9.0f;
    for (int64_t j = 1; j < n - 1; j++) o[j] = ((s[j - 1] + s[j]) + s[j + 1]) / 9.0f;
    o[n - 1] = ((s[n - 2] + s[n - 1]) + s[n - 2]) / 9.0f;
}

/* The 3x3 window means of x, x^2 and x y at row i of one plane: mu, xx, xy (W each); y's rows are y_row
 * apart; v is scratch of 3 W. */
static void window_row(const float *x, const float *y, int64_t y_row, int64_t H, int64_t W, int64_t i, float *v,
                       float *mu, float *xx, float *xy) {
    const float *xa = x + reflect(i - 1, H) * W, *xb = x + i * W, *xc = x + reflect(i + 1, H) * W;
    const float *ya = y + reflect(i - 1, H) * y_row, *yb = y + i * y_row, *yc = y + reflect(i + 1, H) * y_row;
    column_sum1(xa, xb, xc, v, W);
    column_sum(xa, xa, xb, xb, xc, xc, v + W, W);
    column_sum(xa, ya, xb, yb, xc, yc, v + 2 * W, W);
    row_mean(v, mu, W);
    row_mean(v + W, xx, W);
    row_mean(v + 2 * W, xy, W);
}

/* SSIM's parts at one pixel of one channel. */
typedef struct {
    float n1, n2, d1, d2, d, r, s;
} ssim_t;

static inline ssim_t ssim_at(float mu_x, float xx, float xy, float mu_y, float yy) {
    ssim_t p;
    float ab = mu_x * mu_y, a2 = mu_x * mu_x, b2 = mu_y * mu_y;
    p.n1 = 2.0f * ab + SSIM_C1;
    p.n2 = (xy - ab) * 2.0f + SSIM_C2;
    p.d1 = (a2 + b2) + SSIM_C1;
    p.d2 = (((xx - a2) + yy) - b2) + SSIM_C2;
    p.d = p.d1 * p.d2;
    p.r = (p.n1 * p.n2) / p.d;
    p.s = (1.0f - p.r) * 0.5f;
    return p;
}

static void forward_image(const job_t *job, int64_t b, float *scratch) {
    const int64_t C = job->C, H = job->H, W = job->W, plane = H * W;
    float *v = scratch, *restrict mu = v + 3 * W, *restrict xx = mu + W, *restrict xy = xx + W;
    float *restrict acc_s = xy + W, *restrict acc_l = acc_s + W;
    float *err = job->out + b * plane;
    for (int64_t i = 0; i < H; i++) {
        memset(acc_s, 0, sizeof(float) * 2 * W);
        for (int64_t c = 0; c < C; c++) {
            const int64_t off = (b * C + c) * plane, yo = job->y_off[b] + c * job->y_plane;
            const float *x = job->x + off, *y = job->y + yo;
            const float *restrict my = job->mu_y + yo + i * job->y_row, *restrict yy = job->yy + yo + i * job->y_row;
            window_row(x, y, job->y_row, H, W, i, v, mu, xx, xy);
            const float *restrict xr = x + i * W, *restrict yr = y + i * job->y_row;
            for (int64_t j = 0; j < W; j++) {
                ssim_t p = ssim_at(mu[j], xx[j], xy[j], my[j], yy[j]);
                float s = p.s < 0.0f ? 0.0f : (p.s > 1.0f ? 1.0f : p.s);
                acc_s[j] += s;
                acc_l[j] += fabsf(xr[j] - yr[j]);
            }
        }
        float *e = err + i * W;
        for (int64_t j = 0; j < W; j++) e[j] = (acc_s[j] / (float)C) * 0.85f + 0.15f * (acc_l[j] / (float)C);
    }
}

/* The adjoint of a reflection-padded 3-tap sum along one line of n values: a[k] = s[k-1] + s[k] + s[k+1]
 * (those that exist), and the reflected taps fold back: a[1] += s[0], a[n-2] += s[n-1]. */
static inline void adjoint_line(const float *s, float *a, int64_t n) {
    a[0] = s[0] + s[1];
    for (int64_t k = 1; k < n - 1; k++) a[k] = (s[k - 1] + s[k]) + s[k + 1];
    a[n - 1] = s[n - 2] + s[n - 1];
    a[1] += s[0];
    a[n - 2] += s[n - 1];
}

/* One row's gradients of the window means mu_x, xx and xy (pm, pxx, pxy) from the error's gradient g. */
static void gradient_row(const float *restrict mu, const float *restrict xx, const float *restrict xy,
                         const float *restrict my, const float *restrict yy, const float *restrict g, float cn,
                         float *restrict pm, float *restrict pxx, float *restrict pxy, int64_t W) {
    for (int64_t j = 0; j < W; j++) {
        ssim_t p = ssim_at(mu[j], xx[j], xy[j], my[j], yy[j]);
        float inside = (p.s >= 0.0f && p.s <= 1.0f) ? 1.0f : 0.0f;
        float g_n = (g[j] * cn) * inside / p.d;  /* of n = n1 n2 (SSIM = n / d) */
        float g_d = -(g_n * p.r);
        float g_n1 = g_n * p.n2, g_n2 = g_n * p.n1, g_d1 = g_d * p.d2, g_d2 = g_d * p.d1;
        pm[j] = 2.0f * ((g_n1 - g_n2) * my[j] + (g_d1 - g_d2) * mu[j]);
        pxx[j] = g_d2;
        pxy[j] = 2.0f * g_n2;
    }
}

static void backward_image(const job_t *job, int64_t b, float *scratch) {
    const int64_t C = job->C, H = job->H, W = job->W, plane = H * W;
    const float cn = -0.85f / (2.0f * (float)C), cl = 0.15f / (float)C;
    float *P = scratch;                    /* 3 planes: gradients of the window means mu_x, xx, xy */
    float *v = P + 3 * plane, *restrict mu = v + 3 * W, *restrict xx = mu + W, *restrict xy = xx + W;
    float *col = xy + W, *restrict row = col + 3 * W;
    const float *g = job->g + b * plane;
    for (int64_t c = 0; c < C; c++) {
        const int64_t off = (b * C + c) * plane, yo = job->y_off[b] + c * job->y_plane, y_row = job->y_row;
        const float *x = job->x + off, *y = job->y + yo, *my = job->mu_y + yo, *yy = job->yy + yo;
        float *gx = job->out + off;
        for (int64_t i = 0; i < H; i++) {
            window_row(x, y, y_row, H, W, i, v, mu, xx, xy);
            gradient_row(mu, xx, xy, my + i * y_row, yy + i * y_row, g + i * W, cn, P + i * W, P + plane + i * W,
                         P + 2 * plane + i * W, W);
        }
        /* the window means' adjoint (rows, then columns, each folding the reflected border), / 9 */
        for (int64_t i = 0; i < H; i++) {
            for (int k = 0; k < 3; k++) {
                const float *q = P + k * plane;
                float *a = col + k * W;
                const float *up = i > 0 ? q + (i - 1) * W : NULL, *mid = q + i * W;
                const float *down = i < H - 1 ? q + (i + 1) * W : NULL;
                for (int64_t j = 0; j < W; j++) {
                    float s = up ? up[j] + mid[j] : mid[j];
                    if (down) s += down[j];
                    a[j] = s;
                }
                if (i == 1) for (int64_t j = 0; j < W; j++) a[j] += q[j];
                if (i == H - 2) for (int64_t j = 0; j < W; j++) a[j] += q[(H - 1) * W + j];
                adjoint_line(a, row + k * W, W);
            }
            const float *restrict xr = x + i * W, *restrict yr = y + i * y_row, *restrict gr = g + i * W;
            float *restrict o = gx + i * W;
            for (int64_t j = 0; j < W; j++) {
                float d = xr[j] - yr[j];
                float sign = d > 0.0f ? 1.0f : (d < 0.0f ? -1.0f : 0.0f);
                o[j] = row[j] / 9.0f + 2.0f * (row[W + j] / 9.0f) * xr[j] + (row[2 * W + j] / 9.0f) * yr[j]
                       + sign * (gr[j] * cl);
            }
        }
    }
}

static void forward_item(const void *job, int64_t b, float *scratch) { forward_image((const job_t *)job, b, scratch); }
static void backward_item(const void *job, int64_t b, float *scratch) { backward_image((const job_t *)job, b, scratch); }

/* err (B, 1, H, W) of prediction x against the target y with its window means mu_y, yy (the layout above).
 * Returns 0 on success. */
int sesc_photometric_forward(const float *x, const float *y, const float *mu_y, const float *yy, const int64_t *y_off,
                             int64_t y_plane, int64_t y_row, float *err, int64_t B, int64_t C, int64_t H, int64_t W,
                             int threads) {
    job_t job = {x, y, mu_y, yy, NULL, y_off, y_plane, y_row, err, B, C, H, W};
    if (H < 2 || W < 2) return 1;
    return parallel_for(forward_item, &job, B, (size_t)(8 * W), threads);
}

/* grad_x (B, C, H, W) of sum(g * err). Returns 0 on success. */
int sesc_photometric_backward(const float *x, const float *y, const float *mu_y, const float *yy,
                              const int64_t *y_off, int64_t y_plane, int64_t y_row, const float *g, float *grad_x,
                              int64_t B, int64_t C, int64_t H, int64_t W, int threads) {
    job_t job = {x, y, mu_y, yy, g, y_off, y_plane, y_row, grad_x, B, C, H, W};
    if (H < 2 || W < 2) return 1;
    return parallel_for(backward_item, &job, B, (size_t)(3 * H * W + 12 * W), threads);
}
