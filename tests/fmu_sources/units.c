/* Constant outputs in units the FMU defines itself (see c_fmus.py): r0 length (metre),
 * r1 gap (millimetre), r2 temperature (degC), r3 acceleration (m/s2), r4 distance (furlong,
 * without a BaseUnit). */
#define NR 5
#define NI 0
#define NB 0
#define NS 0
#define NX 0
#define NZ 0
#define CS_STEP 0.01
static const int XI[1] = {0}, DXI[1] = {0};
#include "fmi_frame.h"

static void start(Model *m) {
    for (int i = 0; i < NR; i++) m->r[i] = 1.0;
}
static void calculate(Model *m) {}
static void indicators(Model *m, double *z) {}
static void event(Model *m) {}
