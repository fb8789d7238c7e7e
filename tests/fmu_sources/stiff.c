/* A stiff linear lag x' = -k (x - sin t), x(0) = 0: r0 x, r1 der(x), r2 k (1/s).
 * With k = 1e4, an explicit fixed step of 1 ms is unstable (h k = 10); the solution is
 * x = (k^2 sin t - k cos t + k e^(-k t)) / (1 + k^2). */
#define NR 3
#define NI 0
#define NB 0
#define NS 0
#define NX 1
#define NZ 0
#define CS_STEP 1e-5
static const int XI[1] = {0}, DXI[1] = {1};
#include <math.h>
#include "fmi_frame.h"

static void start(Model *m) { m->r[2] = 1e4; }
static void calculate(Model *m) { m->r[1] = -m->r[2] * (m->r[0] - sin(m->time)); }
static void indicators(Model *m, double *z) {}
static void event(Model *m) {}
