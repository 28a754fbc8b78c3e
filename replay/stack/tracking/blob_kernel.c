/* The blob tracker's arithmetic in C (replay/stack/tracking/dots.py and blobs.py): the
 * shape tests of _candidate with the ellipse residual of _shape, the filled contour and the
 * sub-pixel centre of _refine, all three in one call (blob_candidate), and the local
 * threshold of binarize. Every figure is computed by the same operations in the same order
 * as the Python code (integer sums where Python's are integer-valued, the same
 * left-to-right double expressions, -ffp-contract=off), or rebuilds what OpenCV computes
 * from exact integers, so the two paths give the same bits;
 * tests/replay/stack/tracking/test_blob_kernel.py checks it.
 */
#include <math.h>
#include <stdint.h>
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

/* numpy's disc test of _disc: (c - cx)^2 + dr2 <= rr. */
static int in_disc(int c, double cx, double dr2, double rr) {
    double dc = (double)c - cx;
    return dc * dc + dr2 <= rr;
}

/* The k-th smallest (0-based) of a[0..n) (no NaN), by quickselect; a is reordered. */
static double kth_double(double *a, int n, int k) {
    int lo = 0, hi = n - 1;
    while (lo < hi) {
        double pivot = a[lo + (hi - lo) / 2];
        int i = lo, j = hi;
        while (i <= j) {
            while (a[i] < pivot) i++;
            while (a[j] > pivot) j--;
            if (i <= j) {
                double t = a[i];
                a[i] = a[j];
                a[j] = t;
                i++;
                j--;
            }
        }
        if (k <= j) hi = j;
        else if (k >= i) lo = i;
        else return a[k];
    }
    return a[k];
}

/* _refine: 1 and (out[0], out[1]) = the centre [ROI pixels + origin], 0 if the blob fails
 * the contrast check or has no weight, -1 if the border holds other blobs (the plane's
 * least squares on part of the border: the Python code does that case).
 * gray, bw: the ROI's first pixel and the row stride [bytes] of the region they live in;
 * own: the filled contour, h x w contiguous, zero outside the blob's box (bx, by, bw_, bh)
 * [ROI pixels]; inv: the inverse normal matrix (3 x 3, row major) of the border design of
 * an h x w ROI; disc: centre (cx2 / 2, cy2 / 2), radius rad2 / 2 [ROI pixels]. */
int blob_refine(const uint8_t *gray, long gstride, const uint8_t *bw, long bstride,
                const uint8_t *own, int h, int w, int bx, int by, int bw_, int bh,
                const double *inv,
                int cx2, int cy2, int rad2, int ox, int oy, double min_contrast,
                double max_bg_spread, double *out) {
    int hist[256], dev[256], inner[256];
    memset(hist, 0, sizeof hist);
    memset(dev, 0, sizeof dev);
    memset(inner, 0, sizeof inner);
    if (h < 2 || w < 2 || w > 2047) return -1;
    long n = 0;
    double s0 = 0.0, s1 = 0.0, s2 = 0.0; /* design.T @ border: integers, exact */
    for (int r = 0; r < h; r += h - 1) { /* top and bottom rows */
        const uint8_t *row = gray + r * gstride;
        for (int c = 0; c < w; c++) {
            int v = row[c];
            hist[v]++;
            s0 += v;
            s1 += (double)c * v;
            s2 += (double)r * v;
        }
        n += w;
    }
    for (int r = 1; r < h - 1; r++) { /* left and right columns */
        int v = gray[r * gstride], u = gray[r * gstride + w - 1];
        hist[v]++;
        hist[u]++;
        s0 += v + u;
        s1 += (double)(w - 1) * u;
        s2 += (double)r * v + (double)r * u;
        n += 2;
    }
    double bg = (double)kth_u8(hist, n / 2);
    for (int v = 0; v < 256; v++) {
        if (hist[v]) dev[(int)fabs(v - bg)] += hist[v];
    }
    double spread = 1.4826 * (double)kth_u8(dev, n / 2);
    long n_own = 0;
    int bx1 = bx + bw_, by1 = by + bh;
    int part[4][256]; /* four histograms: a dot's grey levels are alike, and one histogram
                         would wait on its own last store at every pixel */
    memset(part, 0, sizeof part);
    for (int r = by; r < by1; r++) {
        const uint8_t *g = gray + r * gstride, *o = own + r * w;
        int c = bx;
        for (; c + 3 < bx1; c += 4) {
            part[0][g[c]] += o[c];
            part[1][g[c + 1]] += o[c + 1];
            part[2][g[c + 2]] += o[c + 2];
            part[3][g[c + 3]] += o[c + 3];
        }
        for (; c < bx1; c++) part[0][g[c]] += o[c];
    }
    for (int v = 0; v < 256; v++) {
        inner[v] = part[0][v] + part[1][v] + part[2][v] + part[3][v];
        n_own += inner[v];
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
    double rad = rad2 / 2.0, rr = rad * rad, cx = cx2 / 2.0;
    double g00 = 0, g10 = 0, g01 = 0, g20 = 0, g11 = 0, g02 = 0, i00 = 0, i10 = 0, i01 = 0;
    for (int r = 0; r < h; r++) {
        double dr = (double)r - cy2 / 2.0;
        double dr2 = dr * dr;
        if (dr2 > rr) continue;
        /* the disc's columns in this row: an interval around cx (dc * dc + dr2 is exact:
         * quarters below 2^50), found with the same test as numpy's */
        double half = sqrt(rr - dr2);
        int lo = (int)ceil(cx - half), hi = (int)floor(cx + half);
        while (lo - 1 >= 0 && in_disc(lo - 1, cx, dr2, rr)) lo--; /* sqrt's rounding */
        while (lo <= hi && !in_disc(lo, cx, dr2, rr)) lo++;
        while (hi + 1 <= w - 1 && in_disc(hi + 1, cx, dr2, rr)) hi++;
        while (hi >= lo && !in_disc(hi, cx, dr2, rr)) hi--;
        if (lo < 0) lo = 0;
        if (hi > w - 1) hi = w - 1;
        if (lo > hi) continue;
        const uint8_t *g = gray + r * gstride, *m = bw + r * bstride, *o = own + r * w;
        /* row sums in 32 bits: at most 255 * w^2 for w < 2^11 (the caller's limit) */
        int32_t rs = 0, rsc = 0, rsc2 = 0, ri = 0, ric = 0;
        for (int c = lo; c <= hi; c++) {
            int32_t k = (m[c] == 0) | (o[c] != 0);
            int32_t kc = k * c;
            int32_t v = k * g[c];
            rs += k;
            rsc += kc;
            rsc2 += kc * c;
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
    double med = kth_double(sorted, m, m / 2), worst = 0.0;
    for (int i = 0; i < m; i++) {
        double e = fabs(work[i] - med);
        if (e > worst) worst = e;
    }
    return worst * sqrt(m00 / M_PI);
}

/* _candidate and _shape of a contour of m points (x, y int32 pairs) whose bounding box is
 * bw_ x bh [px]: 1 and out = {area [px^2], circularity} if it looks like a whole dot, else
 * 0 (out[2] = the ellipse residual [px] where it was computed, else NaN).
 * lim = {MIN_AREA, largest area, MIN_FILL, MAX_FILL, MAX_FILL_SMALL, MIN_CIRCULARITY,
 * MAX_ELLIPSE_RESID, -, -, the residual's limit per px of equivalent radius (0: none)};
 * work holds 2 m doubles. OpenCV's figures are rebuilt as OpenCV forms them: contourArea and the moments' a_pq from integer sums (exact, in any order),
 * the moments' scale factors 1/2, 1/6, 1/12, 1/24 as doubles, the central moments from
 * m10 / m00, and arcLength as a double sum of float square roots in contour order. */
int blob_shape(const int32_t *xy, int m, int bw_, int bh, const double *lim, double *work,
               double *out) {
    out[2] = NAN;
    if (m < 1) return 0;
    int64_t a00 = 0, a10 = 0, a01 = 0, a20 = 0, a11 = 0, a02 = 0;
    double per = 0.0;
    int64_t x1 = xy[2 * (m - 1)], y1 = xy[2 * (m - 1) + 1];
    float fx1 = (float)x1, fy1 = (float)y1;
    for (int i = 0; i < m; i++) {
        int64_t x = xy[2 * i], y = xy[2 * i + 1];
        int64_t dxy = x1 * y - x * y1, sx = x1 + x, sy = y1 + y;
        a00 += dxy;
        a10 += dxy * sx;
        a01 += dxy * sy;
        a20 += dxy * (x1 * sx + x * x);
        a11 += dxy * (x1 * (sy + y1) + x * (sy + y));
        a02 += dxy * (y1 * sy + y * y);
        float fx = (float)x, fy = (float)y, dx = fx - fx1, dy = fy - fy1;
        if (m > 1) per += (double)sqrtf(dx * dx + dy * dy);
        x1 = x;
        y1 = y;
        fx1 = fx;
        fy1 = fy;
    }
    double a0 = fabs((double)a00 * 0.5);
    double area = a0 + per / 2.0 + M_PI / 4.0;
    if (!(lim[0] <= area && area <= lim[1])) return 0;
    long box = (long)(bw_ - 1) * (long)(bh - 1);
    double fill = a0 / (double)(box > 1 ? box : 1);
    double max_fill = area >= 200.0 ? lim[3] : lim[4];
    if (!(lim[2] <= fill && fill <= max_fill)) return 0;
    double pp = (per + M_PI) * (per + M_PI);
    if (4.0 * M_PI * area / pp < lim[5]) return 0;
    /* _shape: the moments (zero unless |a00| > FLT_EPSILON) */
    if (!((double)(a00 < 0 ? -a00 : a00) > 1.1920928955078125e-07)) return 0; /* FLT_EPSILON */
    double sg = a00 > 0 ? 1.0 : -1.0;
    double m00 = (double)a00 * (sg * 0.5), m10 = (double)a10 * (sg * (1.0 / 6.0));
    double m01 = (double)a01 * (sg * (1.0 / 6.0)), m20 = (double)a20 * (sg * (1.0 / 12.0));
    double m11 = (double)a11 * (sg * (1.0 / 24.0)), m02 = (double)a02 * (sg * (1.0 / 12.0));
    if (m00 <= 1.0) return 0;
    double inv = 1.0 / m00, cx = m10 * inv, cy = m01 * inv;
    double mu20 = m20 - m10 * cx, mu11 = m11 - m10 * cy, mu02 = m02 - m01 * cy;
    double area2 = m00 + per / 2.0 + M_PI / 4.0;
    double circ = 4.0 * M_PI * area2 / pp;
    double c00 = mu20 / m00, c01 = mu11 / m00, c11 = mu02 / m00;
    double det = c00 * c11 - c01 * c01;
    if (det <= 1e-9) return 0;
    double resid = ellipse_resid(xy, m, m10 / m00, m01 / m00, c00, c01, c11, det, m00, work);
    out[0] = area2;
    out[1] = circ;
    out[2] = resid;
    /* the residual limit: lim[6] [px], or lim[9] times the equivalent radius where larger */
    double rel = lim[9] * sqrt(area2 / M_PI), limit = rel > lim[6] ? rel : lim[6];
    return !(circ < lim[5] || resid > limit);
}

/* The filled contour of _refine: own (h x w, contiguous) set to 1 at the pixels inside or
 * on the closed polygon of the m contour points (x, y int32 pairs, shifted by (-ox, -oy)),
 * 0 elsewhere; what cv2.drawContours(own, [c], -1, 1, -1, offset=(-ox, -oy)) draws for
 * such a contour. Inside: an odd number of edge crossings to the left of the pixel's
 * centre, an edge crossing the rows y0 <= y < y1 between its end points. Returns 0, or
 * -1 (own untouched) when two consecutive points are not neighbours (a contour not
 * traced pixel by pixel) or a point lies outside own: the caller then draws it. */
int blob_fill(const int32_t *xy, int m, int ox, int oy, uint8_t *own, int h, int w,
              int32_t *cross) {
    if (m < 1) return -1;
    for (int i = 0; i < m; i++) {
        int x = xy[2 * i] - ox, y = xy[2 * i + 1] - oy;
        int j = i + 1 < m ? i + 1 : 0;
        int dx = xy[2 * j] - xy[2 * i], dy = xy[2 * j + 1] - xy[2 * i + 1];
        if (x < 0 || y < 0 || x >= w || y >= h || dx < -1 || dx > 1 || dy < -1 || dy > 1)
            return -1;
    }
    memset(own, 0, (size_t)h * (size_t)w);
    /* per row, the crossings' columns: an edge from row y to y + 1 (or back) crosses row
     * min(y, y_next) at the column of its end point on that row */
    int *count = (int *)cross, *start = (int *)cross + h + 1;
    int *col = (int *)cross + 2 * (h + 1);
    memset(count, 0, (size_t)(h + 1) * sizeof(int));
    for (int i = 0; i < m; i++) {
        int j = i + 1 < m ? i + 1 : 0;
        int y0 = xy[2 * i + 1] - oy, y1 = xy[2 * j + 1] - oy;
        if (y0 != y1) count[y0 < y1 ? y0 : y1]++;
    }
    start[0] = 0;
    for (int r = 0; r < h; r++) start[r + 1] = start[r] + count[r];
    memset(count, 0, (size_t)(h + 1) * sizeof(int));
    for (int i = 0; i < m; i++) {
        int j = i + 1 < m ? i + 1 : 0;
        int x0 = xy[2 * i] - ox, y0 = xy[2 * i + 1] - oy;
        int x1 = xy[2 * j] - ox, y1 = xy[2 * j + 1] - oy;
        if (y0 == y1) continue;
        int r = y0 < y1 ? y0 : y1, c = y0 < y1 ? x0 : x1;
        col[start[r] + count[r]++] = c;
    }
    for (int r = 0; r < h; r++) {
        int *cs = col + start[r], n = count[r];
        for (int a = 1; a < n; a++) { /* insertion sort: a few crossings a row */
            int v = cs[a], b = a - 1;
            while (b >= 0 && cs[b] > v) {
                cs[b + 1] = cs[b];
                b--;
            }
            cs[b + 1] = v;
        }
        uint8_t *row = own + (size_t)r * (size_t)w;
        for (int a = 0; a + 1 < n; a += 2) {
            for (int c = cs[a]; c <= cs[a + 1]; c++) row[c] = 1;
        }
    }
    for (int i = 0; i < m; i++) {
        own[(size_t)(xy[2 * i + 1] - oy) * (size_t)w + (size_t)(xy[2 * i] - ox)] = 1;
    }
    return 0;
}

/* _candidate, then _refine, of one contour in one call (the three functions above in
 * turn). ip: {box width, box height, clipped (the window clips the ROI), ROI's grey
 * address, grey row stride, ROI's mask address, mask row stride, ROI height, ROI width,
 * box x, box y [ROI pixels], inverse normal matrix address, cx2, cy2, rad2, the ROI's
 * origin in the contour's coordinates (x, y), the output origin (x, y)}; dp: lim of
 * blob_shape (min_contrast and max_bg_spread at 7 and 8). out: area, circularity, centre (x, y).
 * Returns 0 (not a dot), -2 (a dot whose ROI the window clips), 1 (a dot and its centre),
 * 2 (a dot that fails the contrast check), -1 (refine needs the numpy code), -3 (fill
 * needs drawContours). */
int blob_candidate(const int32_t *xy, int m, const int64_t *ip, const double *dp,
                   double *work, uint8_t *own, int32_t *cross, double *out) {
    double shape[3];
    if (!blob_shape(xy, m, (int)ip[0], (int)ip[1], dp, work, shape)) return 0;
    out[0] = shape[0];
    out[1] = shape[1];
    if (ip[2]) return -2;
    int h = (int)ip[7], w = (int)ip[8];
    if (blob_fill(xy, m, (int)ip[15], (int)ip[16], own, h, w, cross) != 0) return -3;
    int code = blob_refine((const uint8_t *)(intptr_t)ip[3], (long)ip[4],
                           (const uint8_t *)(intptr_t)ip[5], (long)ip[6], own, h, w,
                           (int)ip[9], (int)ip[10], (int)ip[0], (int)ip[1],
                           (const double *)(intptr_t)ip[11], (int)ip[12], (int)ip[13],
                           (int)ip[14], (int)ip[17], (int)ip[18], dp[7], dp[8], out + 2);
    return code == 1 ? 1 : (code == 0 ? 2 : -1);
}

/* adaptive_dark_rect (binarize): out = 255 where gray <= mean - offset, else 0, the mean
 * over the block x block neighbourhood (rows and columns beyond the image's edges
 * replicate the edge, as OpenCV's BORDER_REPLICATE | BORDER_ISOLATED), rounded to the
 * nearest integer: cv2.adaptiveThreshold(gray, 255, ADAPTIVE_THRESH_MEAN_C,
 * THRESH_BINARY_INV, block, offset). OpenCV rounds sum * (1 / block^2) in float; for
 * block^2 odd the quotient is never half-way, and below block 127 that float product is
 * within 3e-5 of the quotient, nearer than any half-way point (1 / (2 block^2)): the same
 * integer as here, where the sums are exact.
 * Only the pixels of the rectangle x0 <= x < x1, y0 <= y < y1 of the h x w image are made
 * (the neighbourhoods read the image beyond the rectangle: the same bits as the whole
 * mask there), written to out (its first byte the rectangle's top-left pixel, row stride
 * ostride). colsum holds 2 (x1 - x0) + 2 block int32. Returns 0, or -1 for an even block,
 * one of 127 or more, or a rectangle not inside the image. */
int adaptive_dark_rect(const uint8_t *restrict gray, long stride, int h, int w, int block,
                       int offset, int x0, int y0, int x1, int y1, uint8_t *restrict out,
                       long ostride, int32_t *restrict colsum) {
    if (block % 2 == 0 || block < 3 || block >= 127 || h < 1 || w < 1) return -1;
    if (x0 < 0 || y0 < 0 || x1 > w || y1 > h || x0 >= x1 || y0 >= y1) return -1;
    int r = block / 2;
    int cl = x0 - r < 0 ? 0 : x0 - r, ch = x1 + r > w ? w : x1 + r; /* columns read */
    int nc = ch - cl, left = cl - (x0 - r), right = (x1 + r) - ch; /* edge replicas */
    int32_t area = block * block, *pre = colsum + nc; /* pre: x1 - x0 + 2 r + 1 sums */
    const uint8_t *g0 = gray + cl;
    for (int c = 0; c < nc; c++) colsum[c] = 0;
    for (int dy = y0 - r; dy <= y0 + r; dy++) { /* the column sums of output row y0 */
        int y = dy < 0 ? 0 : (dy >= h ? h - 1 : dy);
        const uint8_t *restrict g = g0 + (long)y * stride;
        for (int c = 0; c < nc; c++) colsum[c] += g[c];
    }
    int32_t base = (2 * offset - 1) * area, twice = 2 * area;
    for (int y = y0; y < y1; y++) {
        if (y > y0) { /* slide the column sums down one row */
            int add = y + r >= h ? h - 1 : y + r, sub = y - r - 1 < 0 ? 0 : y - r - 1;
            const uint8_t *restrict ga = g0 + (long)add * stride;
            const uint8_t *restrict gs = g0 + (long)sub * stride;
            int32_t *restrict cs = colsum;
            for (int c = 0; c < nc; c++) cs[c] += (int32_t)ga[c] - (int32_t)gs[c];
        }
        /* prefix sums over the columns x0 - r .. x1 - 1 + r, the image's edge columns
         * replicated: the block sum at x0 + i is pre[i + 2 r + 1] - pre[i] (exact, below
         * 2^31) */
        int32_t acc = 0, first = colsum[0], last = colsum[nc - 1];
        int j = 0;
        pre[j++] = 0;
        for (int k = 0; k < left; k++) pre[j++] = acc += first;
        for (int c = 0; c < nc; c++) pre[j++] = acc += colsum[c];
        for (int k = 0; k < right; k++) pre[j++] = acc += last;
        const uint8_t *restrict g = gray + (long)y * stride + x0;
        uint8_t *restrict o = out + (long)(y - y0) * ostride;
        const int32_t *restrict lo = pre, *restrict hi = pre + 2 * r + 1;
        /* dark: g - round(s / area) <= -offset, i.e. round(s / area) >= g + offset, i.e.
         * 2 s >= (2 (g + offset) - 1) area (no half-way case) */
        for (int x = 0; x < x1 - x0; x++) {
            int32_t s2 = 2 * (hi[x] - lo[x]);
            o[x] = s2 >= (int32_t)g[x] * twice + base ? 255 : 0;
        }
    }
    return 0;
}
