/*
 * Private to the psr_ecu library: what its translation units share.
 * psr_ecu_law.c and psr_ecu_guard.c are the per-tick code (no libm, no
 * library call at all: test_ecu_law.py checks their undefined symbols);
 * psr_ecu_params.c validates and derives the constants (may use libm).
 */
#ifndef PSR_ECU_INTERNAL_H
#define PSR_ECU_INTERNAL_H

#include "psr_ecu.h"

/* gate and watchdog states (model.safety.StreamState, loop.watchdog.WatchState) */
enum { PSR_ECU_WAITING = 0, PSR_ECU_FRESH = 1, PSR_ECU_STALE = 2 };

/* psr_ecu_params.c: the gains as psr_real and the constants derived from them */
void psr_ecu_apply_gains_(psr_ecu_state *st, const psr_ecu_gains *g);

#endif /* PSR_ECU_INTERNAL_H */
