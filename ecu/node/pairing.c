/*
 * loop/pairing.py's ActuatorPairing in C: which actuator_state reading answers
 * sprung_accel sample k. exact (lockstep): the pair of the same stamp, once both
 * are there; newest (realtime): on arrival, the newest reading not newer than k
 * and at most max_age ticks older. The rule and why: docs/CONTROL.md.
 */
#include <string.h>

#include "ecu_node.h"

#define CAP (ECU_PAIR_BUFFER + 2)

static ecu_pair_item *at(ecu_pair_queue *q, size_t i) {
    return &q->items[(q->head + i) % CAP];
}

static void pop_front(ecu_pair_queue *q) {
    q->head = (q->head + 1u) % CAP;
    q->count--;
}

/* keep the item sorted by stamp; one of the same stamp is replaced (a dict's key) */
static void keep(ecu_pair_queue *q, const ecu_pair_item *item, uint64_t *dropped) {
    size_t i = q->count, j;
    while (i > 0u && at(q, i - 1u)->t > item->t) {
        i--;
    }
    if (i > 0u && at(q, i - 1u)->t == item->t) {
        *at(q, i - 1u) = *item;
        return;
    }
    q->count++;
    for (j = q->count - 1u; j > i; j--) {
        *at(q, j) = *at(q, j - 1u);
    }
    *at(q, i) = *item;
    if (q->count > ECU_PAIR_BUFFER) {  /* the other topic stopped: forget the oldest */
        pop_front(q);
        (*dropped)++;
    }
}

static void count_age(ecu_pairing *p, int64_t age_ns) {
    int64_t ticks = (age_ns + p->dt_ns / 2) / p->dt_ns;
    p->age_counts[ticks < ECU_PAIR_AGE_BINS - 1 ? ticks : ECU_PAIR_AGE_BINS - 1]++;
}

void ecu_pairing_init(ecu_pairing *p, int exact, int64_t dt_ns, int64_t max_age_ticks) {
    memset(p, 0, sizeof *p);
    p->exact = exact;
    p->dt_ns = dt_ns;
    p->max_age_ns = max_age_ticks * dt_ns;
}

static size_t match(ecu_pairing *p, ecu_pair *out, size_t cap) {
    size_t n = 0;
    while (p->accel.count > 0u && p->readings.count > 0u && n < cap) {
        ecu_pair_item *a = at(&p->accel, 0), *r = at(&p->readings, 0);
        if (a->t == r->t) {
            out[n].t = a->t;
            out[n].accel = a->v[0];
            out[n].has_reading = 1;
            memcpy(out[n].reading, r->v, sizeof r->v);
            n++;
            pop_front(&p->accel);
            pop_front(&p->readings);
            count_age(p, 0);
        } else if (r->t < a->t) {
            pop_front(&p->readings);
            p->unpaired_actuator++;
        } else {
            pop_front(&p->accel);
            p->unpaired_accel++;
        }
    }
    return n;
}

size_t ecu_pairing_reading(ecu_pairing *p, int64_t t, const double reading[3], ecu_pair *out,
                           size_t cap) {
    ecu_pair_item item;
    item.t = t;
    memcpy(item.v, reading, sizeof item.v);
    if (!p->exact) {
        ecu_pair_queue *q = &p->readings;
        if (q->count > 0u && t <= at(q, q->count - 1u)->t) {  /* out of order: the newer wins */
            if (t == at(q, q->count - 1u)->t) {
                *at(q, q->count - 1u) = item;
            }
            return 0;
        }
        *at(q, q->count) = item;
        q->count++;
        if (q->count > ECU_PAIR_BUFFER) {
            pop_front(q);
            p->unpaired_actuator++;
        }
        return 0;
    }
    keep(&p->readings, &item, &p->unpaired_actuator);
    return match(p, out, cap);
}

size_t ecu_pairing_sample(ecu_pairing *p, int64_t t, double accel, ecu_pair *out, size_t cap) {
    ecu_pair_queue *q = &p->readings;
    ecu_pair_item *r;
    if (p->exact) {
        ecu_pair_item item;
        memset(&item, 0, sizeof item);
        item.t = t;
        item.v[0] = accel;
        keep(&p->accel, &item, &p->unpaired_accel);
        return match(p, out, cap);
    }
    if (cap == 0u) {
        return 0;
    }
    /* readings older than the newest one not newer than t are never used again */
    while (q->count > 1u && at(q, 1)->t <= t) {
        pop_front(q);
    }
    out[0].t = t;
    out[0].accel = accel;
    out[0].has_reading = 0;
    if (q->count == 0u || at(q, 0)->t > t) {
        p->unpaired_accel++;
        return 1;
    }
    r = at(q, 0);
    if (t - r->t > p->max_age_ns) {
        p->unpaired_accel++;
        return 1;
    }
    count_age(p, t - r->t);
    out[0].has_reading = 1;
    memcpy(out[0].reading, r->v, sizeof r->v);
    return 1;
}
