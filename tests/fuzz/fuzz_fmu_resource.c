/* Seeded random mutation of an FMU resource file (onepedal.txt) through the FMU's own loader, start and
 * steps: what a Simulink or Dymola user's machine reads. Built with AddressSanitizer and UBSan by
 * tests/test_fuzz_fmu.py; any sanitizer report or crash fails it.
 *
 * usage: fuzz_fmu_resource SEED_FILE WORK_FILE N_CASES RNG_SEED
 * prints one line: "cases N loaded L started S" */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "op_fmu.h"

static unsigned long long rng = 88172645463325252ULL;
static unsigned long long next_u(void)
{
    rng ^= rng << 13;
    rng ^= rng >> 7;
    rng ^= rng << 17;
    return rng;
}
static size_t below(size_t n) { return n ? (size_t)(next_u() % n) : 0; }

static const char *const k_tokens[] = {"nan", "inf", "-inf", "1e308", "-1e308", "0", "-1", "2147483648", "99999999999",
                                       "1e-320", "", " ", "stage", "param", "rule", "target", "signal", "lock",
                                       "refkind", "end", "onepedal-fmu", "kind", "\n", "#", "0x10", "3.5"};

/* One mutation of buf (len bytes, capacity cap) in place; returns the new length. */
static size_t mutate(char *buf, size_t len, size_t cap)
{
    const int op = (int)below(7);
    if (len == 0) return 0;
    if (op == 0) { /* flip a byte */
        buf[below(len)] = (char)below(256);
    } else if (op == 1) { /* delete a span */
        const size_t a = below(len), n = 1 + below(64);
        const size_t e = a + n > len ? len : a + n;
        memmove(buf + a, buf + e, len - e);
        len -= e - a;
    } else if (op == 2 || op == 3) { /* replace a token (a word between spaces) with a special one */
        const char *t = k_tokens[below(sizeof k_tokens / sizeof k_tokens[0])];
        size_t a = below(len), e, tl = strlen(t);
        while (a > 0 && buf[a - 1] != ' ' && buf[a - 1] != '\n') --a;
        e = a;
        while (e < len && buf[e] != ' ' && buf[e] != '\n') ++e;
        if (len - (e - a) + tl < cap) {
            memmove(buf + a + tl, buf + e, len - e);
            memcpy(buf + a, t, tl);
            len = len - (e - a) + tl;
        }
    } else if (op == 4) { /* duplicate a line */
        size_t a = below(len), e;
        while (a > 0 && buf[a - 1] != '\n') --a;
        e = a;
        while (e < len && buf[e] != '\n') ++e;
        if (e < len) ++e;
        if (len + (e - a) < cap) {
            memmove(buf + e + (e - a), buf + e, len - e);
            memcpy(buf + e, buf + a, e - a);
            len += e - a;
        }
    } else if (op == 5) { /* drop a whole line */
        size_t a = below(len), e;
        while (a > 0 && buf[a - 1] != '\n') --a;
        e = a;
        while (e < len && buf[e] != '\n') ++e;
        if (e < len) ++e;
        memmove(buf + a, buf + e, len - e);
        len -= e - a;
    } else { /* truncate */
        len = below(len);
    }
    return len;
}

int main(int argc, char **argv)
{
    FILE *f;
    char *seed, *buf;
    size_t n_seed, cap, len;
    long cases, i, loaded = 0, started = 0;
    op_fmu *m;
    if (argc != 5) return 2;
    f = fopen(argv[1], "rb");
    if (!f) return 2;
    fseek(f, 0, SEEK_END);
    n_seed = (size_t)ftell(f);
    fseek(f, 0, SEEK_SET);
    cap = 2 * n_seed + 4096;
    seed = (char *)malloc(n_seed + 1);
    buf = (char *)malloc(cap);
    m = (op_fmu *)calloc(1, sizeof *m);
    if (!seed || !buf || !m || fread(seed, 1, n_seed, f) != n_seed) return 2;
    fclose(f);
    cases = atol(argv[3]);
    rng ^= (unsigned long long)atol(argv[4]) * 0x9E3779B97F4A7C15ULL;
    for (i = 0; i < cases; ++i) {
        int k, n_mut = 1 + (int)below(4);
        memcpy(buf, seed, n_seed);
        len = n_seed;
        if (i > 0)
            for (k = 0; k < n_mut; ++k) len = mutate(buf, len, cap);
        f = fopen(argv[2], "wb");
        if (!f) return 2;
        fwrite(buf, 1, len, f);
        fclose(f);
        memset(m, 0, sizeof *m);
        if (op_fmu_load(m, argv[2]) == OP_OK) {
            ++loaded;
            op_fmu_reset(m);
            if (op_fmu_start(m, 0.0) == OP_OK) {
                int s;
                op_real y;
                uint32_t vr;
                ++started;
                for (s = 0; s < 3; ++s) op_fmu_step(m, m->time_s, m->cfg.dt_s);
                for (vr = 0; vr < (uint32_t)op_fmu_n_vars(m) + 2; ++vr) op_fmu_get(m, vr, &y);
            }
        }
        op_fmu_free(m);
        if (i == 0 && loaded != 1) {
            fprintf(stderr, "the unmutated seed does not load: %s\n", m->msg);
            return 3;
        }
    }
    printf("cases %ld loaded %ld started %ld\n", cases, loaded, started);
    free(seed);
    free(buf);
    free(m);
    return 0;
}
