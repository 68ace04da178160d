/* Sliding-histogram kernel of the one-hot detector (Safa et al. 2021, eqs. 16-21).
 *
 * The same computation as avoid/detectors/safa.py's numpy path, in O(L (D + 4)) per profile:
 * a histogram of the centroid weights per one-hot slot over the training cells is updated by
 * four cells as the cell under test moves one bin, then eq. (20) is evaluated on it. Loaded
 * with ctypes; no Python API, so any C99 compiler builds it.
 */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define MAX_LEVELS 256

static inline int level_of(double xi, int D) {
    /* the quantiser of safa.onehot_level, with the same floating-point operations */
    double scaled = xi * -(double)D + ((double)D + 1e-12);
    int level = (int)scaled;
    return level < D - 1 ? level : D - 1;
}

/* x: [frames, padded] normalised magnitudes, mirrored by half = train + guard on each side.
 * out: [frames, bins]. centroid: weights 1 - xi + eps (eq. 19), else 1. l2: the L2 norm. */
int safa_score(const double *x, int64_t frames, int64_t bins, int64_t train, int64_t guard,
               int64_t D, int64_t centroid, int64_t l2, double eps, double *out) {
    if (D < 2 || D > MAX_LEVELS || train < 1 || guard < 0) return -1;
    const int64_t half = train + guard, padded = bins + 2 * half;
    const int64_t start_r = train + 2 * guard + 1, n_slots = D - 1;
    int level[4096];
    double weight[4096];
    if (padded > 4096) return -2;
    for (int64_t f = 0; f < frames; ++f) {
        const double *row = x + f * padded;
        double *res = out + f * bins;
        for (int64_t i = 0; i < padded; ++i) {
            level[i] = level_of(row[i], (int)D);
            weight[i] = centroid ? (1.0 + eps) - row[i] : 1.0;
        }
        double hist[MAX_LEVELS] = {0.0};
        double gamma = 0.0;
        for (int64_t i = 0; i < train; ++i) {
            int64_t a = i, b = start_r + i;
            gamma += weight[a] + weight[b];
            if (level[a] < n_slots) hist[level[a]] += weight[a];
            if (level[b] < n_slots) hist[level[b]] += weight[b];
        }
        for (int64_t n = 0; n < bins; ++n) {
            if (n > 0) {
                /* slide both blocks one bin: drop their first cells, take the next ones */
                const int64_t drop[2] = {n - 1, n - 1 + start_r};
                const int64_t take[2] = {n - 1 + train, n - 1 + start_r + train};
                for (int k = 0; k < 2; ++k) {
                    int64_t d = drop[k], t = take[k];
                    gamma += weight[t] - weight[d];
                    if (level[d] < n_slots) hist[level[d]] -= weight[d];
                    if (level[t] < n_slots) hist[level[t]] += weight[t];
                }
            }
            const int c = level[n + half];
            const double inv_gamma = 1.0 / gamma;
            if (!l2) {
                if (c < n_slots) {
                    res[n] = 1.0 - hist[c] * inv_gamma;
                } else {
                    double peak = 0.0;
                    for (int64_t d = 0; d < n_slots; ++d) peak = hist[d] > peak ? hist[d] : peak;
                    res[n] = peak * inv_gamma;
                }
            } else {
                double sq = 0.0;
                for (int64_t d = 0; d < n_slots; ++d) sq += hist[d] * hist[d];
                sq *= inv_gamma * inv_gamma;
                if (c < n_slots) sq += 1.0 - 2.0 * hist[c] * inv_gamma;
                res[n] = sqrt(sq > 0.0 ? sq : 0.0);
            }
        }
    }
    return 0;
}

/* The detector as the paper's reference code computes it (safa.py, quant="paper"): the slot of
 * a normalised magnitude is round((1 - xi) D) + 1, one-hot when below D, else the zero code;
 * the weights of CUT i are 1 - x_j / max(window) over the window clipped at the borders (no
 * mirror), with the G + 1 cells [z0, z0 + G] zeroed, z0 = i - G inside and min(i, train) near
 * the left border; normalised to sum 1. Score: 1 - N[slot(i)] for a one-hot CUT, 0 for a zero
 * one or when no weight is left. x: [frames, bins] normalised; out: [frames, bins]. */
static inline int64_t paper_slot(double xi, int64_t D) {
    /* numpy's round is half-to-even, as C99's nearbyint in the default rounding mode */
    return (int64_t)nearbyint((1.0 - xi) * (double)D) + 1;
}

int safa_paper_score(const double *x, int64_t frames, int64_t bins, int64_t train,
                     int64_t guard, int64_t D, int64_t centroid, double *out) {
    if (D < 2 || D > MAX_LEVELS || train < 1 || guard < 0 || bins > 4096) return -1;
    const int64_t half = train + guard;
    int64_t slot[4096];
    for (int64_t f = 0; f < frames; ++f) {
        const double *row = x + f * bins;
        double *res = out + f * bins;
        for (int64_t j = 0; j < bins; ++j) slot[j] = paper_slot(row[j], D);
        for (int64_t i = 0; i < bins; ++i) {
            const int64_t c = slot[i];
            res[i] = 0.0;
            if (c >= D) continue; /* the zero code: max_n (0 - N_n) = 0, N_0 being 0 */
            const int64_t lo = i - half > 0 ? i - half : 0;
            const int64_t hi = i + half < bins - 1 ? i + half : bins - 1;
            const int64_t z0 = i >= half ? i - guard : (i < train ? i : train);
            /* one pass: sum_j (1 - x_j / peak) = n - S / peak over the kept cells, and the
             * same over the kept cells of the CUT's slot */
            double peak = 0.0, sum_kept = 0.0, sum_same = 0.0;
            int64_t n_kept = 0, n_same = 0;
            const int64_t z1 = z0 + guard; /* zeroed: [z0, z1], inside [lo, hi] */
            for (int64_t j = z0; j <= z1; ++j) peak = row[j] > peak ? row[j] : peak;
            for (int k = 0; k < 2; ++k) {
                const int64_t a = k ? z1 + 1 : lo, b = k ? hi : z0 - 1;
                for (int64_t j = a; j <= b; ++j) {
                    const double v = row[j];
                    const int same_slot = slot[j] == c;
                    peak = v > peak ? v : peak;
                    sum_kept += v;
                    n_same += same_slot;
                    sum_same += same_slot ? v : 0.0;
                }
                n_kept += b >= a ? b - a + 1 : 0;
            }
            if (!(peak > 0.0)) continue;
            double gamma, same;
            if (centroid) {
                gamma = (double)n_kept - sum_kept / peak;
                same = (double)n_same - sum_same / peak;
            } else {
                gamma = (double)n_kept;
                same = (double)n_same;
            }
            if (gamma > 1e-12 * (double)(n_kept + 1)) res[i] = 1.0 - same / gamma;
        }
    }
    return 0;
}

/* Bases of every peak of every profile (avoid/detectors/peaks.py, the same definitions):
 * a peak is an interior bin above its left and not below its right neighbour; its left
 * (right) base is the lowest bin between it and the nearest strictly higher bin on that
 * side, or the border, or the edge of a window of wlen bins centred on it (wlen 0: none).
 * x: [frames, bins]; left, right: [frames, bins], written at peaks only (0 elsewhere). */
int peak_bases(const double *x, int64_t frames, int64_t bins, int64_t wlen, double *left,
               double *right) {
    const int64_t half = wlen > 0 ? (wlen - 1) / 2 : bins;
    for (int64_t f = 0; f < frames; f++) {
        const double *p = x + f * bins;
        double *lb = left + f * bins, *rb = right + f * bins;
        for (int64_t i = 0; i < bins; i++) lb[i] = rb[i] = 0.0;
        for (int64_t i = 1; i + 1 < bins; i++) {
            const double h = p[i];
            if (!(h > p[i - 1] && h >= p[i + 1])) continue;
            double m = h;
            const int64_t lo = i - half > 0 ? i - half : 0;
            for (int64_t j = i - 1; j >= lo && p[j] <= h; j--) if (p[j] < m) m = p[j];
            lb[i] = m;
            m = h;
            const int64_t hi = i + half < bins - 1 ? i + half : bins - 1;
            for (int64_t j = i + 1; j <= hi && p[j] <= h; j++) if (p[j] < m) m = p[j];
            rb[i] = m;
        }
    }
    return 0;
}

/* OS-CFAR (avoid/detectors/cfar_os.py): the score x / max(z, low) of every cell under test,
 * z the r-th smallest (0-based) of its 2 train training cells, the same as the numpy path's
 * np.partition (z is one of the cells) and the same division.
 *
 * z is carried from bin to bin with lt and le, the counts of the cells below it and up to it:
 * it is the r-th smallest while lt <= r < le. Per bin two cells leave and two come in, which
 * updates both counts in O(1); only when z is no longer the r-th smallest (about 2 bins in 3
 * on range profiles) a scan of the cells moves it to the next lower or higher value. The
 * scans have no data-dependent branch (selects and counts), unlike the insertion into a sorted
 * copy of the cells this replaces.
 *
 * The cells are compared as the bit patterns of their doubles read as int64: for values >= 0
 * (as_profiles refuses negatives and NaN) that order is the order of the values, with -0.0
 * below +0.0, which changes no selected value but the sign of a zero (and max(z, low)
 * erases that). x: [frames, bins], mirrored here by half = train + guard on each side (the
 * mirror of _common.mirror_pad); out: [frames, bins]. */
static inline int64_t os_largest_below(const int64_t *a, const int64_t *b, int64_t t,
                                       int64_t z) {
    int64_t m0 = INT64_MIN, m1 = INT64_MIN;
    for (int64_t j = 0; j < t; ++j) {
        const int64_t c0 = a[j] < z ? a[j] : INT64_MIN, c1 = b[j] < z ? b[j] : INT64_MIN;
        m0 = c0 > m0 ? c0 : m0;
        m1 = c1 > m1 ? c1 : m1;
    }
    return m0 > m1 ? m0 : m1;
}

static inline int64_t os_smallest_above(const int64_t *a, const int64_t *b, int64_t t,
                                        int64_t z) {
    int64_t m0 = INT64_MAX, m1 = INT64_MAX;
    for (int64_t j = 0; j < t; ++j) {
        const int64_t c0 = a[j] > z ? a[j] : INT64_MAX, c1 = b[j] > z ? b[j] : INT64_MAX;
        m0 = c0 < m0 ? c0 : m0;
        m1 = c1 < m1 ? c1 : m1;
    }
    return m0 < m1 ? m0 : m1;
}

/* the cells of blocks a and b below bound (z for those below z, z + 1 for those up to z) */
static inline int64_t os_count(const int64_t *a, const int64_t *b, int64_t t, int64_t bound) {
    int64_t c0 = 0, c1 = 0;
    for (int64_t j = 0; j < t; ++j) {
        c0 += a[j] < bound;
        c1 += b[j] < bound;
    }
    return c0 + c1;
}

/* z, a cell value with lt cells below it and le up to it, moved to the r-th smallest cell */
static inline int64_t os_settle(const int64_t *a, const int64_t *b, int64_t t, int64_t r,
                                int64_t z, int64_t *lt, int64_t *le) {
    while (*lt > r) {
        z = os_largest_below(a, b, t, z);
        *le = *lt;
        *lt = os_count(a, b, t, z);
    }
    while (*le <= r) {
        z = os_smallest_above(a, b, t, z);
        *lt = *le;
        *le = os_count(a, b, t, z + 1);
    }
    return z;
}

int os_cfar_score(const double *x, int64_t frames, int64_t bins, int64_t train, int64_t guard,
                  int64_t r, double low, double *out) {
    const int64_t half = train + guard, padded = bins + 2 * half, n = 2 * train;
    const int64_t right = train + 2 * guard + 1; /* offset of the right cells from the left */
    if (train < 1 || guard < 0 || half >= bins || r < 0 || r >= n) return -1;
    int64_t *row = malloc((size_t)padded * sizeof(int64_t));
    if (row == NULL) return -2;
    for (int64_t f = 0; f < frames; ++f) {
        const double *cut = x + f * bins;
        double *res = out + f * bins;
        memcpy(row + half, cut, (size_t)bins * sizeof(double));
        for (int64_t j = 1; j <= half; ++j) {
            row[half - j] = row[half + j];
            row[half + bins - 1 + j] = row[half + bins - 1 - j];
        }
        /* the CUT i sits at i + half: left cells i .. i+train-1, right i+right .. */
        int64_t z = row[0];
        int64_t lt = os_count(row, row + right, train, z);
        int64_t le = os_count(row, row + right, train, z + 1);
        for (int64_t i = 0; i < bins; ++i) {
            if (i > 0) {
                const int64_t o0 = row[i - 1], o1 = row[i - 1 + right];
                const int64_t n0 = row[i - 1 + train], n1 = row[i - 1 + right + train];
                lt += (int64_t)(n0 < z) + (n1 < z) - (o0 < z) - (o1 < z);
                le += (int64_t)(n0 <= z) + (n1 <= z) - (o0 <= z) - (o1 <= z);
            }
            z = os_settle(row + i, row + i + right, train, r, z, &lt, &le);
            double zd;
            memcpy(&zd, &z, sizeof zd);
            res[i] = cut[i] / (zd > low ? zd : low);
        }
    }
    free(row);
    return 0;
}

/* The first set bit of det in a .. b (b + 1 when none; a when a > b): a bin detected in a
 * window. A window of up to 64 bins is read from the two words it lies across, shifted and
 * masked, without a branch on the bits; det has a spare zero word past the window's last. */
static inline int64_t count_trailing_zeros(uint64_t bits) {
#if defined(__GNUC__) || defined(__clang__)
    return __builtin_ctzll(bits);
#else
    int64_t low = 0;
    while (!((bits >> low) & 1)) ++low;
    return low;
#endif
}

static inline int64_t first_detected(const uint64_t *det, int64_t a, int64_t b) {
    if (a > b) return a;
    if (b - a < 64) {
        const int64_t word = a >> 6, off = a & 63;
        uint64_t bits = det[word] >> off | (det[word + 1] << 1) << (63 - off);
        bits &= ~UINT64_C(0) >> (63 - (b - a));
        return bits ? a + count_trailing_zeros(bits) : b + 1;
    }
    int64_t word = a >> 6;
    uint64_t bits = det[word] & (~UINT64_C(0) << (a & 63));
    while (!bits) {
        if (++word > b >> 6) return b + 1;
        bits = det[word];
    }
    const int64_t at = (word << 6) + count_trailing_zeros(bits);
    return at <= b ? at : b + 1;
}

/* The greedy maximum matching of a group's sorted labels lab[0 .. n-1] to the detected bins
 * of its window lo .. hi (bit b - lo of det): each label in turn, ascending, takes the
 * leftmost free detected bin of [l - tol, l + tol] (exact for windows of one width:
 * avoid/roc.py _cluster_matched). Its state at label i is the first bin not yet looked at,
 * j[i] (j[n] after the last), and the bin label i took, took[i] (-1: none); the bins taken
 * rise with the labels. After bins first .. last (of the window) became detected, rerun from
 * the first label that could choose otherwise: the labels before it are those that took a
 * bin left of `first`, or whose windows end before it, and so choose the same (their state
 * unchanged). It stops at a label where j is again what it was and no later label can see
 * the new bins (j past them, or windows starting after them): from there every choice is
 * the same. Returns the change in matched labels. */
static int64_t group_rematch(const uint64_t *det, int64_t lo, int64_t hi, const int64_t *lab,
                             int64_t n, int64_t tol, int64_t *j, int64_t *took, int64_t from,
                             int64_t first, int64_t last) {
    while (from < n - 1 && took[from] >= 0 && took[from] < first) ++from;
    int64_t at = j[from], change = 0;
    for (int64_t i = from; i < n; ++i) {
        if (at == j[i] && i > from && (at > last || lab[i] - tol > last)) return change;
        j[i] = at;
        int64_t a = lab[i] - tol > at ? lab[i] - tol : at;
        const int64_t b = lab[i] + tol < hi ? lab[i] + tol : hi;
        a = first_detected(det, a - lo, b - lo) + lo;
        const int64_t now = a <= b;
        change += now - (took[i] >= 0);
        took[i] = now ? a : -1;
        at = a + now;
    }
    j[n] = at;
    return change;
}

/* The key of a double in the reverse order of the values: -0.0 as 0.0 (no NaN). */
static inline uint64_t descending_key(double x) {
    uint64_t bits;
    x += 0.0;
    memcpy(&bits, &x, sizeof bits);
    return bits >> 63 ? bits : ~(bits | (UINT64_C(1) << 63));
}

/* order[0 .. w-1]: the indexes of v by descending value (ties in any order). A counting sort
 * on the top 16 bits of the keys (sign, exponent and 4 bits of mantissa: the scores of a
 * window span a few decades, so its buckets hold about one value each), then an insertion
 * sort of what is left out of order (within a bucket). key: scratch of w; count: of
 * SORT_DIGITS + 1; spare: of w. When the keys span more digits, an insertion sort alone. */
enum { SORT_DIGITS = 4096 };
static void sort_descending(const double *v, int64_t w, int64_t *order, uint64_t *key,
                            int64_t *count, int64_t *spare) {
    uint64_t low = UINT64_MAX, high = 0;
    for (int64_t i = 0; i < w; ++i) {
        key[i] = descending_key(v[i]);
        const uint64_t d = key[i] >> 48;
        low = d < low ? d : low;
        high = d > high ? d : high;
    }
    if (w > 0 && high - low < SORT_DIGITS) {
        const int64_t span = (int64_t)(high - low) + 1;
        for (int64_t d = 0; d <= span; ++d) count[d] = 0;
        for (int64_t i = 0; i < w; ++i) ++count[(key[i] >> 48) - low + 1];
        for (int64_t d = 0; d < span; ++d) count[d + 1] += count[d];
        for (int64_t i = 0; i < w; ++i) spare[count[(key[i] >> 48) - low]++] = i;
    } else {
        for (int64_t i = 0; i < w; ++i) spare[i] = i;
    }
    for (int64_t i = 0; i < w; ++i) {
        const int64_t at = spare[i];
        const uint64_t k = key[at];
        int64_t j = i;
        while (j > 0 && key[order[j - 1]] > k) {
            order[j] = order[j - 1];
            --j;
        }
        order[j] = at;
    }
}

/* The hit values of groups of overlapping labels (avoid/roc.py _group_hit_values, the same
 * values): group g holds labels[start[g] .. stop[g] - 1] (sorted) of frame frame[g], whose
 * windows cover the bins lo .. hi without a hole. Its matched labels at a threshold t are a
 * maximum matching to the bins scoring > t, which can only grow as t falls; so they are
 * #{k : tau_k > t} with tau_k the highest score v such that the bins scoring >= v match k
 * labels (-inf when no v does). The window's bins are added in descending score, the ties of
 * a value together, and the matching updated after each value (`group_rematch`) until every
 * label is matched. out[start[g] + k - 1] = tau_k. scores: [frames, bins], no NaN. */
int roc_group_hit_values(const double *scores, int64_t frames, int64_t bins, const int64_t *frame,
                         const int64_t *start, const int64_t *stop, const int64_t *labels,
                         int64_t n_groups, int64_t tol, double *out) {
    enum { MAX_WINDOW = 4096 };
    int64_t order[MAX_WINDOW], spare[MAX_WINDOW], reach[MAX_WINDOW], count[SORT_DIGITS + 1];
    uint64_t key[MAX_WINDOW];
    int64_t j[MAX_WINDOW + 1];
    uint64_t det[MAX_WINDOW / 64 + 1];
    int64_t took[MAX_WINDOW];
    if (tol < 0) return -1;
    for (int64_t g = 0; g < n_groups; ++g) {
        if (frame[g] < 0 || frame[g] >= frames || stop[g] <= start[g]) return -2;
        const double *row = scores + frame[g] * bins;
        const int64_t *lab = labels + start[g];
        const int64_t n = stop[g] - start[g];
        double *tau = out + start[g];
        const int64_t lo = lab[0] - tol > 0 ? lab[0] - tol : 0;
        const int64_t hi = lab[n - 1] + tol < bins - 1 ? lab[n - 1] + tol : bins - 1;
        const int64_t w = hi - lo + 1;
        if (w > MAX_WINDOW || n > MAX_WINDOW || lab[0] < 0 || lab[n - 1] >= bins) return -3;
        for (int64_t i = 0; i <= ((w - 1) >> 6) + 1; ++i) det[i] = 0;
        sort_descending(row + lo, w, order, key, count, spare);
        /* reach[b]: the first label whose window reaches bin lo + b */
        for (int64_t b = 0, i = 0; b < w; ++b) {
            while (i < n - 1 && lab[i] + tol < lo + b) ++i;
            reach[b] = i;
        }
        for (int64_t i = 0; i < n; ++i) took[i] = -1;
        j[0] = lo;
        group_rematch(det, lo, hi, lab, n, tol, j, took, 0, lo, hi);
        int64_t matched = 0;
        int64_t done = 0; /* tau_1 .. tau_done set */
        for (int64_t i = 0; i < w && done < n;) {
            const double v = row[lo + order[i]];
            int64_t left = w, right = -1;
            for (; i < w && row[lo + order[i]] == v; ++i) {
                det[order[i] >> 6] |= UINT64_C(1) << (order[i] & 63);
                if (order[i] < left) left = order[i];
                if (order[i] > right) right = order[i];
            }
            matched +=
                group_rematch(det, lo, hi, lab, n, tol, j, took, reach[left], lo + left, lo + right);
            while (done < matched) tau[done++] = v;
        }
        while (done < n) tau[done++] = -INFINITY;
    }
    return 0;
}

/* Survival counts (avoid/roc.py _survival_counts, the same counts): for every value i, the
 * number of the ascending thresholds[0 .. T-1] below it, k = #(thresholds < values[i]) (numpy's
 * searchsorted, side "left", for values without NaN), counted in counts[group[i] * (T + 1) + k]
 * (added to).
 *
 * k is looked up by the value's bucket, the top 20 bits of its order key (sign, exponent, 8
 * bits of mantissa): a table over the buckets the thresholds span gives the thresholds below
 * the bucket and those inside it, which are compared one by one (a bucket is 1/256 of an
 * octave: it holds few). A value in a bucket below or above every threshold's is counted
 * below or above them all. Thresholds spanning more buckets than SURVIVAL_SPAN: a binary
 * search per value. */
enum { SURVIVAL_SPAN = 1 << 16 };

static inline uint64_t ascending_key(double x) {
    uint64_t bits;
    x += 0.0; /* -0.0 as 0.0 */
    memcpy(&bits, &x, sizeof bits);
    return bits >> 63 ? ~bits : bits | (UINT64_C(1) << 63);
}

static inline int64_t below_count(const double *t, int64_t T, double v) {
    int64_t base = 0, len = T;
    while (len > 1) {
        const int64_t half = len / 2;
        base += (int64_t)(t[base + half - 1] < v) * half;
        len -= half;
    }
    return base + (int64_t)(len == 1 && t[base] < v);
}

int roc_survival_counts(const double *values, const int64_t *group, int64_t n, int64_t n_groups,
                        const double *thresholds, int64_t T, int64_t *counts) {
    if (T < 0) return -1;
    for (int64_t i = 0; i < n; ++i)
        if (group[i] < 0 || group[i] >= n_groups) return -2;
    if (T == 0) {
        for (int64_t i = 0; i < n; ++i) ++counts[group[i]];
        return 0;
    }
    const int shift = 44;
    const uint64_t d_low = ascending_key(thresholds[0]) >> shift;
    const uint64_t d_high = ascending_key(thresholds[T - 1]) >> shift;
    if (d_high - d_low >= SURVIVAL_SPAN) {
        for (int64_t i = 0; i < n; ++i)
            ++counts[group[i] * (T + 1) + below_count(thresholds, T, values[i])];
        return 0;
    }
    /* first[b], last[b]: the thresholds below bucket d_low - 1 + b, and up to its end; b = 0
     * stands for every bucket below d_low, b = span + 1 for those above d_high */
    const int64_t span = (int64_t)(d_high - d_low) + 1;
    int32_t *first = malloc((size_t)(span + 2) * 2 * sizeof(int32_t));
    if (first == NULL) return -3;
    int32_t *last = first + span + 2;
    first[0] = last[0] = 0;
    first[span + 1] = last[span + 1] = (int32_t)T;
    for (int64_t b = 1, k = 0; b <= span; ++b) {
        const uint64_t d = d_low + (uint64_t)(b - 1);
        first[b] = (int32_t)k;
        while (k < T && (ascending_key(thresholds[k]) >> shift) <= d) ++k;
        last[b] = (int32_t)k;
    }
    for (int64_t i = 0; i < n; ++i) {
        const double v = values[i];
        const uint64_t d = ascending_key(v) >> shift;
        const int64_t b = d < d_low ? 0 : d > d_high ? span + 1 : (int64_t)(d - d_low) + 1;
        int64_t k = first[b];
        for (int64_t j = first[b]; j < last[b]; ++j) k += thresholds[j] < v;
        ++counts[group[i] * (T + 1) + k];
    }
    free(first);
    return 0;
}

/* The values whose bucket (the top 64 - shift bits of their order key, avoid/roc_parts.py
 * prefixes) b has lo <= b < lo + span and table[b - lo] != 0, copied to out in their order;
 * returns how many. A select per value, no branch on the data. No NaN. */
int64_t roc_in_buckets(const double *values, int64_t n, int64_t shift, uint64_t lo,
                       const unsigned char *table, int64_t span, double *out) {
    int64_t k = 0;
    for (int64_t i = 0; i < n; ++i) {
        const uint64_t at = (ascending_key(values[i]) >> shift) - lo; /* wraps below lo */
        const int64_t inside = at < (uint64_t)span ? table[at] != 0 : 0;
        out[k] = values[i];
        k += inside;
    }
    return k;
}

/* The lowest and highest bucket (top 64 - shift bits of the order key) of n > 0 values, and
 * (roc_bucket_counts) the count of the values in each bucket lo .. lo + span - 1, added to
 * counts (every value's bucket must lie there). No NaN. */
int roc_bucket_range(const double *values, int64_t n, int64_t shift, uint64_t *low_high) {
    if (n <= 0) return -1;
    uint64_t low = UINT64_MAX, high = 0;
    for (int64_t i = 0; i < n; ++i) {
        const uint64_t b = ascending_key(values[i]) >> shift;
        low = b < low ? b : low;
        high = b > high ? b : high;
    }
    low_high[0] = low;
    low_high[1] = high;
    return 0;
}

int roc_bucket_counts(const double *values, int64_t n, int64_t shift, uint64_t lo, int64_t span,
                      int64_t *counts) {
    for (int64_t i = 0; i < n; ++i) {
        const uint64_t at = (ascending_key(values[i]) >> shift) - lo;
        if (at >= (uint64_t)span) return -1;
        ++counts[at];
    }
    return 0;
}
