/* x' = 1 whose Co-Simulation step discards the rest of the run from `discard_at` s on,
 * without asking to terminate (FMI 2 fmi2Discard, FMI 3 fmi3Discard).
 * r0 x, r1 der(x), r2 discard_at (s). */
#define NR 3
#define NI 0
#define NB 0
#define NS 0
#define NX 1
#define NZ 0
#define CS_STEP 0.01
static const int XI[1] = {0}, DXI[1] = {1};
#include "fmi_frame.h"

static void start(Model *m) { m->r[2] = 0.35; }
static void calculate(Model *m) { m->r[1] = 1.0; }
static void indicators(Model *m, double *z) {}
static void event(Model *m) {
    m->next_event = m->r[2];
    m->next_event_defined = true;
    m->discard = m->time >= m->r[2] - EPS;
}
