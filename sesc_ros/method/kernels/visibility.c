/* Which target columns a source view sees, per pair row (the spatial term's overlap band,
 * losses/view_synthesis.py overlap_columns; geometry.py source_visibility is the torch code).
 *
 * A target pixel (u, v) at depth d lands at q = d (A (u, v, 1)) + b in the source (geometry.py
 * to_source_grid: grid_sample's normalised coordinates times the source depth q_z); the source sees it
 * when q_z > eps, |q_x| <= q_z and |q_y| <= q_z. seen[r, u] is 1 when it sees a pixel of column u in any row.
 * In torch that is a dozen passes over a (rows, 3, H W) tensor to reduce it to (rows, W) flags; here
 * each pixel's three coordinates live in registers.
 *
 * Layout: depth (R, H, W) contiguous float32 (rows row0 .. row0 + H - 1 of the image), A (R, 3, 3),
 * b (R, 3), seen (R, W) uint8. */
#include <stdint.h>
#include <string.h>

#include "parallel.h"

typedef struct {
    const float *depth, *A, *b;
    uint8_t *seen;
    int64_t H, W, row0;
    float eps;
} job_t;

/* hits[j] |= whether row (depth d) pixel j lands inside the source; c* are the row's parts of A (u, v, 1). */
static void seen_row(const float *restrict d, float a0, float a1, float a2, float cx, float cy, float cz, float b0,
                     float b1, float b2, float eps, int32_t *restrict hits, int64_t W) {
    for (int32_t j = 0; j < (int32_t)W; j++) {  /* int32: AVX2 converts int32, not int64, to float */
        float u = (float)j;
        float x = (a0 * u + cx) * d[j] + b0;
        float y = (a1 * u + cy) * d[j] + b1;
        float z = (a2 * u + cz) * d[j] + b2;
        hits[j] |= (z > eps) & (x <= z) & (-x <= z) & (y <= z) & (-y <= z);
    }
}

static void pair_item(const void *ctx, int64_t r, float *scratch) {
    const job_t *job = (const job_t *)ctx;
    const float *A = job->A + 9 * r, *b = job->b + 3 * r;
    int32_t *hits = (int32_t *)scratch;  /* W of them: int32 flags vectorize with the float arithmetic */
    memset(hits, 0, sizeof(int32_t) * (size_t)job->W);
    for (int64_t i = 0; i < job->H; i++) {
        float v = (float)(job->row0 + i);
        /* each coordinate's row part A_k1 v + A_k2 (A (u, v, 1) sums u's term first) */
        seen_row(job->depth + (r * job->H + i) * job->W, A[0], A[3], A[6], A[1] * v + A[2], A[4] * v + A[5],
                 A[7] * v + A[8], b[0], b[1], b[2], job->eps, hits, job->W);
    }
    uint8_t *seen = job->seen + r * job->W;
    for (int64_t j = 0; j < job->W; j++) seen[j] = (uint8_t)hits[j];
}

/* seen (R, W): 1 where the source view of pair row r sees a pixel of target column u. Returns 0 on success. */
int sesc_seen_columns(const float *depth, const float *A, const float *b, int64_t R, int64_t H, int64_t W,
                      int64_t row0, float eps, uint8_t *seen, int threads) {
    job_t job = {depth, A, b, seen, H, W, row0, eps};
    return parallel_for(pair_item, &job, R, (size_t)W, threads);
}
