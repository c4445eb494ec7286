/*
 * auv_random.h: the random numbers of the native plant, numpy's default_rng in C.
 *
 * The Python plant draws from numpy.random.default_rng(seed): the PCG64 bit generator (128-bit
 * LCG, XSL-RR output), seeded through numpy's SeedSequence.  This file does the same, so that a
 * seed names the same stream in both builds:
 *
 *   auv_pcg64_seed        SeedSequence(seed).generate_state(4, uint64) -> PCG64's (state, inc),
 *                         the same 256 bits as numpy (tested against bit_generator.state);
 *   auv_pcg64_next        one 64-bit output, numpy's next_uint64;
 *   auv_random_double     Generator.random(): (next >> 11) * 2^-53, bit for bit numpy's;
 *   auv_standard_normal   Generator.standard_normal(): the 256-level ziggurat with numpy's use of
 *                         the 64 bits (8 bits of layer, 1 of sign, 52 of magnitude; tail by
 *                         Marsaglia's method; wedges by rejection), so it consumes the same draws;
 *   auv_standard_exponential  Generator.standard_exponential() likewise (3 bits dropped, 8 of
 *                         layer, 53 of magnitude).
 *
 * The ziggurat tables are computed at instantiation (auv_ziggurat_init) in double precision from
 * the Marsaglia-Tsang recurrences, with the layer area v derived from the tail start r; numpy's
 * tables were computed more precisely, so a normal or exponential deviate agrees with numpy's to
 * about 4e-14 relative (measured), not bit for bit; the acceptance tests agree but for events of
 * probability ~1e-13 per draw, so the two streams stay aligned.  Uniform draws are bit-identical.
 *
 * No global state: a generator is 32 bytes of plain data (part of the FMU state), the tables are
 * constant data of the instance.
 */
#ifndef AUV_RANDOM_H
#define AUV_RANDOM_H

#include <stdint.h>

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility push(hidden)
#endif

/* PCG64: 128-bit state and increment as (high, low) 64-bit halves; inc is odd. */
typedef struct {
    uint64_t state_hi, state_lo, inc_hi, inc_lo;
} AuvPcg64;

typedef struct {
    uint64_t ki[256]; /* normal: acceptance bounds of the 52-bit magnitude per layer */
    double wi[256], fi[256];
    uint64_t ke[256]; /* exponential: acceptance bounds of the 53-bit magnitude */
    double we[256], fe[256];
} AuvZiggurat;

/* numpy.random.default_rng(seed) for a non-negative integer seed (< 2^64). */
void auv_pcg64_seed(AuvPcg64 *g, uint64_t seed);
uint64_t auv_pcg64_next(AuvPcg64 *g);
double auv_random_double(AuvPcg64 *g);
/* A plausible generator state (an odd increment): 1. */
int auv_pcg64_valid(const AuvPcg64 *g);

void auv_ziggurat_init(AuvZiggurat *z);
double auv_standard_normal(AuvPcg64 *g, const AuvZiggurat *z);
double auv_standard_exponential(AuvPcg64 *g, const AuvZiggurat *z);

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility pop
#endif

#endif /* AUV_RANDOM_H */
