/* The per-blob arithmetic of replay/stack/tracking/blobs.py in C: the sub-pixel centre of
 * _refine and the ellipse residual of _shape. Every figure is computed by the same
 * operations in the same order as the Python code (integer sums where Python's are
 * integer-valued, the same left-to-right double expressions, -ffp-contract=off), so the
 * two paths give the same bits; tests/replay/stack/tracking/test_blob_kernel.py checks it.
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#ifndef M_PI
#define M_PI 3.14159265358979323846 /* the double nearest to pi, as math.pi */
#endif

/* The k-th smallest (0-based) of n grey levels 0..255, by counting. */
static int kth_u8(const int *hist, long k) {
    long seen = 0;
    for (int v = 0; v < 256; v++) {
        seen += hist[v];
        if (seen > k) return v;
    }
    return 255;
}

static int cmp_double(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* _refine: 1 and (out[0], out[1]) = the centre [ROI pixels + origin], 0 if the blob fails
 * the contrast check or has no weight, -1 if the border holds other blobs (the plane's
 * least squares on part of the border: the Python code does that case).
 * gray, bw: the ROI's first pixel and the row stride [bytes] of the region they live in;
 * own: the filled contour, h x w contiguous; inv: the inverse normal matrix (3 x 3, row
 * major) of the border design of an h x w ROI; disc: centre (cx2 / 2, cy2 / 2), radius
 * rad2 / 2 [ROI pixels]. */
int blob_refine(const uint8_t *gray, long gstride, const uint8_t *bw, long bstride,
                const uint8_t *own, int h, int w, const double *inv, int cx2, int cy2,
                int rad2, int ox, int oy, double min_contrast, double max_bg_spread,
                double *out) {
    int hist[256], dev[256], inner[256];
    memset(hist, 0, sizeof hist);
    memset(dev, 0, sizeof dev);
    memset(inner, 0, sizeof inner);
    long n = 0;
    double s0 = 0.0, s1 = 0.0, s2 = 0.0; /* design.T @ border: integers, exact */
    for (int r = 0; r < h; r++) {
        const uint8_t *row = gray + r * gstride;
        int edge = (r == 0 || r == h - 1);
        for (int c = 0; c < w; c++) {
            if (!(edge || c == 0 || c == w - 1)) continue;
            int v = row[c];
            hist[v]++;
            n++;
            s0 += v;
            s1 += (double)c * v;
            s2 += (double)r * v;
        }
    }
    if (n == 0) return 0;
    double bg = (double)kth_u8(hist, n / 2);
    for (int v = 0; v < 256; v++) {
        if (hist[v]) dev[(int)fabs(v - bg)] += hist[v];
    }
    double spread = 1.4826 * (double)kth_u8(dev, n / 2);
    long n_own = 0;
    for (int r = 0; r < h; r++) {
        for (int c = 0; c < w; c++) {
            if (own[r * w + c]) {
                inner[gray[r * gstride + c]]++;
                n_own++;
            }
        }
    }
    if (n_own == 0) return 0;
    double contrast = bg - (double)kth_u8(inner, n_own / 2);
    if (contrast < min_contrast || spread > max_bg_spread * contrast) return 0;
    double lim = fmax(4.0, 3.0 * spread);
    for (int v = 0; v < 256; v++) {
        if (hist[v] && fabs(v - bg) > lim) return -1;
    }
    if (n < 8) return -1;
    double a = inv[0] * s0 + inv[1] * s1 + inv[2] * s2;
    double b = inv[3] * s0 + inv[4] * s1 + inv[5] * s2;
    double d = inv[6] * s0 + inv[7] * s1 + inv[8] * s2;
    double rad = rad2 / 2.0, rr = rad * rad;
    double g00 = 0, g10 = 0, g01 = 0, g20 = 0, g11 = 0, g02 = 0, i00 = 0, i10 = 0, i01 = 0;
    for (int r = 0; r < h; r++) {
        double dr = (double)r - cy2 / 2.0;
        double dr2 = dr * dr;
        long rs = 0, rsc = 0, rsc2 = 0, ri = 0, ric = 0;
        for (int c = 0; c < w; c++) {
            double dc = (double)c - cx2 / 2.0;
            if (!(dc * dc + dr2 <= rr)) continue;
            if (!(bw[r * bstride + c] == 0 || own[r * w + c])) continue;
            long v = gray[r * gstride + c];
            rs += 1;
            rsc += c;
            rsc2 += (long)c * c;
            ri += v;
            ric += v * c;
        }
        g00 += rs;
        g10 += rsc;
        g01 += (double)rs * r;
        g20 += rsc2;
        g11 += (double)rsc * r;
        g02 += (double)rs * r * r;
        i00 += ri;
        i10 += ric;
        i01 += (double)ri * r;
    }
    double total = a * g00 + b * g10 + d * g01 - i00;
    if (total <= 0.0) return 0;
    double sx = a * g10 + b * g20 + d * g11 - i10;
    double sy = a * g01 + b * g11 + d * g02 - i01;
    out[0] = (double)ox + sx / total;
    out[1] = (double)oy + sy / total;
    return 1;
}

/* _shape's ellipse residual [px]: the largest deviation of the contour's m points (x, y)
 * (int32 pairs) from the moment ellipse (centre (mx, my), normalised central moments c00,
 * c01, c11, det), scaled by sqrt(m00 / pi); work holds 2 m doubles. */
double ellipse_resid(const int32_t *xy, int m, double mx, double my, double c00, double c01,
                     double c11, double det, double m00, double *work) {
    for (int i = 0; i < m; i++) {
        double dx = (double)xy[2 * i] - mx, dy = (double)xy[2 * i + 1] - my;
        work[i] = sqrt((c11 * dx * dx - 2.0 * c01 * dx * dy + c00 * dy * dy) / det) / 2.0;
    }
    for (int i = 0; i < m; i++) {
        if (isnan(work[i])) return NAN; /* numpy's max propagates it */
    }
    double *sorted = work + m;
    memcpy(sorted, work, (size_t)m * sizeof(double));
    qsort(sorted, (size_t)m, sizeof(double), cmp_double);
    double med = sorted[m / 2], worst = 0.0;
    for (int i = 0; i < m; i++) {
        double e = fabs(work[i] - med);
        if (e > worst) worst = e;
    }
    return worst * sqrt(m00 / M_PI);
}
