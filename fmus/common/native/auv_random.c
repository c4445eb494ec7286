/*
 * auv_random.c: PCG64 seeded as numpy's SeedSequence does, uniform, normal and exponential
 * deviates as numpy's Generator draws them (see auv_random.h).
 */
#include <math.h>

#include "auv_random.h"

/* ---- 128-bit arithmetic on (high, low) halves (C99 has no 128-bit integer) --------------------- */

static uint64_t mul_hi64(uint64_t a, uint64_t b)
{
    uint64_t a_lo = a & 0xFFFFFFFFu, a_hi = a >> 32, b_lo = b & 0xFFFFFFFFu, b_hi = b >> 32;
    uint64_t lo_lo = a_lo * b_lo, hi_lo = a_hi * b_lo, lo_hi = a_lo * b_hi, hi_hi = a_hi * b_hi;
    uint64_t cross = (lo_lo >> 32) + (hi_lo & 0xFFFFFFFFu) + lo_hi;
    return hi_hi + (hi_lo >> 32) + (cross >> 32);
}

/* PCG's default 128-bit multiplier 0x2360ED051FC65DA44385DF649FCCF645 */
#define MULT_HI 0x2360ED051FC65DA4ull
#define MULT_LO 0x4385DF649FCCF645ull

static void step(AuvPcg64 *g)
{
    /* state = state * MULT + inc (mod 2^128) */
    uint64_t hi = mul_hi64(g->state_lo, MULT_LO) + g->state_hi * MULT_LO + g->state_lo * MULT_HI;
    uint64_t lo = g->state_lo * MULT_LO;
    uint64_t sum = lo + g->inc_lo;
    hi += g->inc_hi + (sum < lo ? 1u : 0u);
    g->state_hi = hi;
    g->state_lo = sum;
}

uint64_t auv_pcg64_next(AuvPcg64 *g)
{
    step(g);
    /* XSL-RR: xor the halves, rotate right by the top 6 bits */
    uint64_t x = g->state_hi ^ g->state_lo;
    unsigned rot = (unsigned)(g->state_hi >> 58);
    return (x >> rot) | (x << ((64u - rot) & 63u));
}

double auv_random_double(AuvPcg64 *g) { return (double)(auv_pcg64_next(g) >> 11) * (1.0 / 9007199254740992.0); }

int auv_pcg64_valid(const AuvPcg64 *g) { return (g->inc_lo & 1u) == 1u; }

/* ---- numpy's SeedSequence (pool of 4 uint32 words) for one integer seed ---------------------------- */

#define INIT_A 0x43b0d7e5u
#define MULT_A 0x931e8875u
#define INIT_B 0x8b51f9ddu
#define MULT_B 0x58f38dedu
#define MIX_MULT_L 0xca01f9ddu
#define MIX_MULT_R 0x4973f715u
#define POOL 4

static uint32_t hashmix(uint32_t value, uint32_t *hash_const)
{
    value ^= *hash_const;
    *hash_const *= MULT_A;
    value *= *hash_const;
    value ^= value >> 16;
    return value;
}

static uint32_t mix(uint32_t x, uint32_t y)
{
    uint32_t result = MIX_MULT_L * x - MIX_MULT_R * y;
    result ^= result >> 16;
    return result;
}

void auv_pcg64_seed(AuvPcg64 *g, uint64_t seed)
{
    /* the seed as little-endian uint32 words: [0] for 0, else as many words as it needs */
    uint32_t entropy[2];
    int n_entropy = 0;
    if (seed == 0) entropy[n_entropy++] = 0;
    while (seed > 0) {
        entropy[n_entropy++] = (uint32_t)(seed & 0xFFFFFFFFu);
        seed >>= 32;
    }
    uint32_t pool[POOL], hash_const = INIT_A;
    for (int i = 0; i < POOL; i++) pool[i] = hashmix(i < n_entropy ? entropy[i] : 0u, &hash_const);
    for (int src = 0; src < POOL; src++)
        for (int dst = 0; dst < POOL; dst++)
            if (src != dst) pool[dst] = mix(pool[dst], hashmix(pool[src], &hash_const));
    /* (no entropy beyond the pool size for a seed < 2^64) */
    /* generate_state(4, uint64): 8 uint32 words, paired little-endian */
    uint32_t words[8];
    uint32_t hb = INIT_B;
    for (int i = 0; i < 8; i++) {
        uint32_t value = pool[i % POOL];
        value ^= hb;
        hb *= MULT_B;
        value *= hb;
        value ^= value >> 16;
        words[i] = value;
    }
    uint64_t v[4];
    for (int i = 0; i < 4; i++) v[i] = (uint64_t)words[2 * i] | ((uint64_t)words[2 * i + 1] << 32);
    /* pcg64_set_seed(state = v[0]:v[1], inc = v[2]:v[3]): pcg_setseq_128_srandom_r */
    g->state_hi = g->state_lo = 0;
    g->inc_hi = (v[2] << 1) | (v[3] >> 63);
    g->inc_lo = (v[3] << 1) | 1u;
    step(g);
    uint64_t lo = g->state_lo + v[1];
    g->state_hi += v[0] + (lo < v[1] ? 1u : 0u);
    g->state_lo = lo;
    step(g);
}

/* ---- ziggurat ------------------------------------------------------------------------------------ */

/* Tail starts r and layer areas v of the 256-layer ziggurats: for the normal f(x) = exp(-x^2/2),
 * v = r f(r) + int_r^inf f (computed to 60 digits); for the exponential f(x) = exp(-x), v = (r + 1) e^-r. */
#define NOR_R 3.6541528853610088
#define NOR_INV_R 0.27366123732975828
#define NOR_V 0.004928673233974655
#define EXP_R 7.6971174701310497
#define EXP_V 0.0039496598225815572

void auv_ziggurat_init(AuvZiggurat *z)
{
    /* Marsaglia and Tsang (2000), "The ziggurat method for generating random variables", with
     * 52-bit (normal) and 53-bit (exponential) magnitudes as numpy uses them. */
    const double m1 = 4503599627370496.0, m2 = 9007199254740992.0; /* 2^52, 2^53 */
    double dn = NOR_R, tn = dn, q = NOR_V / exp(-0.5 * dn * dn);
    z->ki[0] = (uint64_t)((dn / q) * m1);
    z->ki[1] = 0;
    z->wi[0] = q / m1;
    z->wi[255] = dn / m1;
    z->fi[0] = 1.0;
    z->fi[255] = exp(-0.5 * dn * dn);
    for (int i = 254; i >= 1; i--) {
        dn = sqrt(-2.0 * log(NOR_V / dn + exp(-0.5 * dn * dn)));
        z->ki[i + 1] = (uint64_t)((dn / tn) * m1);
        tn = dn;
        z->fi[i] = exp(-0.5 * dn * dn);
        z->wi[i] = dn / m1;
    }
    double de = EXP_R, te = de;
    q = EXP_V / exp(-de);
    z->ke[0] = (uint64_t)((de / q) * m2);
    z->ke[1] = 0;
    z->we[0] = q / m2;
    z->we[255] = de / m2;
    z->fe[0] = 1.0;
    z->fe[255] = exp(-de);
    for (int i = 254; i >= 1; i--) {
        de = -log(EXP_V / de + exp(-de));
        z->ke[i + 1] = (uint64_t)((de / te) * m2);
        te = de;
        z->fe[i] = exp(-de);
        z->we[i] = de / m2;
    }
}

double auv_standard_normal(AuvPcg64 *g, const AuvZiggurat *z)
{
    for (;;) {
        uint64_t r = auv_pcg64_next(g);
        int idx = (int)(r & 0xFF);
        r >>= 8;
        int sign = (int)(r & 1u);
        uint64_t rabs = (r >> 1) & 0x000FFFFFFFFFFFFFull;
        double x = (double)rabs * z->wi[idx];
        if (sign) x = -x;
        if (rabs < z->ki[idx]) return x; /* the rectangle: 99.3 % */
        if (idx == 0) {
            /* the tail beyond r (Marsaglia 1964), 1 - U so that the logarithm stays finite */
            for (;;) {
                double xx = -NOR_INV_R * log1p(-auv_random_double(g));
                double yy = -log1p(-auv_random_double(g));
                if (yy + yy > xx * xx) return ((rabs >> 8) & 1u) ? -(NOR_R + xx) : NOR_R + xx;
            }
        }
        if ((z->fi[idx - 1] - z->fi[idx]) * auv_random_double(g) + z->fi[idx] < exp(-0.5 * x * x)) return x;
    }
}

double auv_standard_exponential(AuvPcg64 *g, const AuvZiggurat *z)
{
    for (;;) {
        uint64_t ri = auv_pcg64_next(g) >> 3;
        int idx = (int)(ri & 0xFF);
        ri >>= 8;
        double x = (double)ri * z->we[idx];
        if (ri < z->ke[idx]) return x; /* 98.9 % */
        if (idx == 0) return EXP_R - log1p(-auv_random_double(g));
        if ((z->fe[idx - 1] - z->fe[idx]) * auv_random_double(g) + z->fe[idx] < exp(-x)) return x;
    }
}
