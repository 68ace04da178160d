/* Byte walks of `avoid roc`'s log reader, compiled into avoid.detectors._safa_kernel (loaded
 * with ctypes, no Python API, so any C99 compiler builds it).
 *
 * mcap_message_spans: the records of one decompressed MCAP chunk, the message records of the
 *   wanted channels as (channel id, payload start, payload stop). The Python walk of
 *   avoid/wire_kernel.py (`message_spans_py`) is the reference: any chunk it would not walk
 *   plainly (a record cut short or past the end, a message record shorter than its fixed
 *   fields) is an error status here, and the Python walk then says what is wrong.
 *
 * pb_scan_fields: the field walk of `avoid.wire.Codec.scan_many` (the numpy loop of
 *   avoid/wire.py, `_walk_fields`), one payload at a time, with the same results: ok,
 *   present, values, start and stop, bit for bit, including where ok is false.
 *
 * gather_spans: the bytes of many spans of one buffer, concatenated.
 */
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#define MCAP_OP_MESSAGE 0x05
#define MCAP_MESSAGE_FIXED 22 /* channel id u16, sequence u32, log and publish time u64 */

static inline uint64_t load_u64(const uint8_t *p) {
    uint64_t v = 0;
    for (int i = 7; i >= 0; --i) v = (v << 8) | p[i];
    return v;
}

/* data[begin:end] is one chunk's records. wanted[channel id] != 0 (65,536 entries) marks the
 * channels to keep; the spans go to channel, start, stop (capacity entries each), absolute
 * offsets in data. Returns their count, -1 for a chunk the Python walk must judge, -2 when
 * capacity is too small. */
int mcap_message_spans(const uint8_t *data, int64_t begin, int64_t end, const uint8_t *wanted,
                       int64_t capacity, int64_t *channel, int64_t *start, int64_t *stop) {
    int64_t off = begin, count = 0;
    while (off < end) {
        if (end - off < 9) return -1;
        const uint8_t opcode = data[off];
        const uint64_t length = load_u64(data + off + 1);
        if (length > (uint64_t)(end - off - 9)) return -1;
        const int64_t next = off + 9 + (int64_t)length;
        if (opcode == MCAP_OP_MESSAGE) {
            if (length < MCAP_MESSAGE_FIXED) return -1;
            const int cid = data[off + 9] | (data[off + 10] << 8);
            if (wanted[cid]) {
                if (count >= capacity) return -2;
                channel[count] = cid;
                start[count] = off + 9 + MCAP_MESSAGE_FIXED;
                stop[count] = next;
                ++count;
            }
        }
        off = next;
    }
    return (int)count;
}

/* One varint as avoid/wire.py's `_varints_at` reads it: a window of 10 bytes from pos (each
 * index clamped to the buffer's last byte), its length up to the first byte without the
 * continuation bit (1 when there is none), valid when there is one, it ends by `end`, and a
 * 10-byte one ends in 0 or 1; the value is summed over the length, modulo 2**64. */
static inline void varint_at(const uint8_t *buf, int64_t size, int64_t pos, int64_t end,
                             uint64_t *value, int64_t *after, int *good) {
    const int64_t last = size - 1;
    int terminator = -1;
    for (int i = 0; i < 10; ++i) {
        const int64_t p = pos + i < last ? pos + i : last;
        if (buf[p] < 0x80) {
            terminator = i;
            break;
        }
    }
    const int length = terminator < 0 ? 1 : terminator + 1;
    uint64_t v = 0;
    for (int i = 0; i < length; ++i) {
        const int64_t p = pos + i < last ? pos + i : last;
        v += (uint64_t)(buf[p] & 0x7F) << (7 * i);
    }
    const int64_t p9 = pos + 9 < last ? pos + 9 : last;
    *value = v;
    *after = pos + length;
    *good = terminator >= 0 && pos + length <= end && (length < 10 || buf[p9] <= 1);
}

/* buf [size]: payload r is buf[begins[r]:ends[r]]. slot_of [n_numbers]: the slot of a field
 * number (-1: not read; the last entry is -1, numbers past it take it). expected [n_slots]:
 * the wire type of each slot's field (-1: a field whose presence sends the payload to
 * protobuf). Outputs, zeroed by the caller (ok set to 1): ok [m], present, values, starts,
 * stops [m, n_slots] (starts and stops relative to the payload's begin). */
int pb_scan_fields(const uint8_t *buf, int64_t size, int64_t m, const int64_t *begins,
                   const int64_t *ends, const int64_t *slot_of, int64_t n_numbers,
                   const int64_t *expected, int64_t n_slots, uint8_t *ok, uint8_t *present,
                   uint64_t *values, int64_t *starts, int64_t *stops) {
    const uint64_t too_long = (uint64_t)1 << 62;
    if (n_numbers < 1 || size < 0) return -1;
    for (int64_t r = 0; r < m; ++r) {
        const int64_t begin = begins[r], e = ends[r];
        if (begin < e && (begin < 0 || e > size)) return -1;
        int64_t pos = begin;
        uint8_t *row_present = present + r * n_slots;
        while (pos < e) {
            uint64_t key, v;
            int64_t at, after;
            int g_key, g_value;
            varint_at(buf, size, pos, e, &key, &at, &g_key);
            const uint64_t number = key >> 3;
            const int64_t wire_type = (int64_t)(key & 7);
            /* protobuf refuses a tag past 32 bits or longer than 5 bytes */
            int good = g_key && number > 0 && key <= 0xFFFFFFFFu && at - pos <= 5;
            varint_at(buf, size, at, e, &v, &after, &g_value);
            const int is_var = wire_type == 0, is_len = wire_type == 2;
            const int64_t fixed = wire_type == 1 ? 8 : (wire_type == 5 ? 4 : 0);
            const int64_t length = (is_len && v < too_long) ? (int64_t)v : 0;
            const int64_t start = is_len ? after : at;
            const int64_t stop = is_var ? after : (is_len ? after + length : at + fixed);
            good = good && (is_var || is_len || fixed > 0) && stop <= e;
            if (is_var || is_len) good = good && g_value && (!is_len || v < too_long);
            const uint64_t clamped = number < (uint64_t)(n_numbers - 1) ? number
                                                                       : (uint64_t)(n_numbers - 1);
            const int64_t slot = slot_of[clamped];
            const int known = slot >= 0 && slot < n_slots;
            if (known && (wire_type != expected[slot] || row_present[slot])) ok[r] = 0;
            if (!good) ok[r] = 0;
            if (good && known) {
                const int64_t k = r * n_slots + slot;
                row_present[slot] = 1;
                values[k] = v;
                starts[k] = start - begin;
                stops[k] = stop - begin;
            }
            if (!good || stop >= e) break;
            pos = stop;
        }
    }
    return 0;
}

/* out = buf[starts[0]:stops[0]] + buf[starts[1]:stops[1]] + ... (out holds their total). */
int gather_spans(const uint8_t *buf, int64_t size, int64_t m, const int64_t *starts,
                 const int64_t *stops, uint8_t *out) {
    int64_t at = 0;
    for (int64_t i = 0; i < m; ++i) {
        const int64_t a = starts[i], b = stops[i];
        if (a < 0 || b < a || b > size) return -1;
        memcpy(out + at, buf + a, (size_t)(b - a));
        at += b - a;
    }
    return 0;
}

/* The packed varint fields buf[bounds[f]:bounds[f + 1]] decoded, as avoid/wire.py's
 * `packed_varints_joined`: values (room for bounds[n] of them) and offsets [n + 1]; the number
 * of values, or -1 where that gives None (a field not ending on a whole varint, a varint of
 * more than 9 bytes). */
int packed_varints(const uint8_t *buf, int64_t n_fields, const int64_t *bounds, uint64_t *values,
                   int64_t *offsets) {
    int64_t count = 0;
    for (int64_t f = 0; f < n_fields; ++f) {
        const int64_t a = bounds[f], b = bounds[f + 1];
        offsets[f] = count;
        if (b < a) return -1;
        if (b > a && buf[b - 1] >= 0x80) return -1;
        int64_t pos = a;
        while (pos < b) {
            uint64_t v = 0;
            int length = 0;
            uint8_t byte;
            do {
                byte = buf[pos++];
                if (length < 9) v |= (uint64_t)(byte & 0x7F) << (7 * length);
                ++length;
            } while (byte >= 0x80);
            if (length > 9) return -1;
            values[count++] = v;
        }
    }
    offsets[n_fields] = count;
    return (int)count;
}

/* mcap_message_spans over the chunks data[begins[r]:ends[r]], r from state[0], the spans
 * appended after the state[1] already found. Returns 0 when all are walked; else the status
 * of the chunk r it stopped at (-1: the Python walk must judge it, -2: capacity), with
 * state[0] = r and state[1] = the spans found before it. */
int mcap_message_spans_many(const uint8_t *data, int64_t n_regions, const int64_t *begins,
                            const int64_t *ends, const uint8_t *wanted, int64_t capacity,
                            int64_t *channel, int64_t *start, int64_t *stop, int64_t *state) {
    int64_t count = state[1];
    for (int64_t r = state[0]; r < n_regions; ++r) {
        const int got = mcap_message_spans(data, begins[r], ends[r], wanted, capacity - count,
                                           channel + count, start + count, stop + count);
        if (got < 0) {
            state[0] = r;
            state[1] = count;
            return got;
        }
        count += got;
    }
    state[0] = n_regions;
    state[1] = count;
    return 0;
}
