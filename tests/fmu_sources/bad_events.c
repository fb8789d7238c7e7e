/* Event handling that goes wrong at the time event it announces for 0.5 s (Model Exchange
 * only: this frame's own Co-Simulation would iterate mode 1 forever).
 * mode 1: from then on every event update asks for another iteration (never converges);
 * mode 2: the update there announces the next event at 0.4 s, before the current time.
 * r0 mode, i0 iterations (event updates at or after 0.5 s). */
#define NR 1
#define NI 1
#define NB 0
#define NS 0
#define NX 0
#define NZ 0
#define CS_STEP 0.01
static const int XI[1] = {0}, DXI[1] = {0};
#include "fmi_frame.h"

static void start(Model *m) { m->r[0] = 1.0; }
static void calculate(Model *m) {}
static void indicators(Model *m, double *z) {}
static void event(Model *m) {
    if (!m->next_event_defined) {
        m->next_event = 0.5;
        m->next_event_defined = true;
    } else if (m->time >= 0.5 - EPS) {
        m->i[0] += 1;
        if (m->r[0] == 1.0) m->iterate_again = true;
        else m->next_event = 0.4;
    }
}
