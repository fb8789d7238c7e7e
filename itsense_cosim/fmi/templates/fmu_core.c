/* Version-independent core of an FMU exported by itsense-cosim (see fmu_core.h). */
#define MODEL_CONFIG_DATA
#include "fmu_core.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define CORE_MAGIC 0x46534954u /* "ITSF" */
#define LOG_CATEGORY "logStatusError"

enum { KIND_UNKNOWN, KIND_TIME, KIND_STATE, KIND_DERIVATIVE, KIND_INPUT, KIND_PARAMETER,
       KIND_OUTPUT };

static int kind_of(unsigned int vr) {
    if (vr == VR_TIME) return KIND_TIME;
    if (vr >= VR_X && vr < VR_X + NX) return KIND_STATE;
    if (vr >= VR_DX && vr < VR_DX + NX) return KIND_DERIVATIVE;
    if (vr >= VR_U && vr < VR_U + NU) return KIND_INPUT;
    if (vr >= VR_P && vr < VR_P + NP) return KIND_PARAMETER;
    if (vr >= VR_Y && vr < VR_Y + NY) return KIND_OUTPUT;
    return KIND_UNKNOWN;
}

static const char *mode_name(int mode) {
    switch (mode) {
    case MODE_INSTANTIATED: return "Instantiated";
    case MODE_INIT: return "Initialization Mode";
    case MODE_EVENT: return "Event Mode";
    case MODE_CONTINUOUS: return "Continuous-Time Mode";
    case MODE_STEP: return "Step Mode";
    case MODE_TERMINATED: return "Terminated";
    default: return "an unknown mode";
    }
}

void core_log(const Core *c, int status, const char *fmt, ...) {
    char message[512];
    va_list ap;
    if (c == NULL || c->log == NULL) return;
    /* Errors are always reported: an importer needs them to explain a failed call. */
    if (status < CORE_ERROR && !c->logging_on) return;
    va_start(ap, fmt);
    vsnprintf(message, sizeof message, fmt, ap);
    va_end(ap);
    c->log(c->log_env, c->instance_name, status, LOG_CATEGORY, message);
}

static void load_start_values(Core *c) {
    memcpy(c->s.r, model_start, sizeof c->s.r);
    c->s.dirty = 1;
}

Core *core_new(const char *instance_name, const char *token, int is_cs, int logging_on,
               core_logger log, void *log_env) {
    Core *c;
    if (instance_name == NULL) instance_name = "";
    c = (Core *)calloc(1, sizeof(Core));
    if (c == NULL) return NULL;
    c->instance_name = (char *)malloc(strlen(instance_name) + 1);
    if (c->instance_name == NULL) {
        free(c);
        return NULL;
    }
    strcpy(c->instance_name, instance_name);
    c->log = log;
    c->log_env = log_env;
    c->logging_on = logging_on;
    if (token == NULL || strcmp(token, MODEL_TOKEN) != 0) {
        core_log(c, CORE_ERROR, "instantiate: the instantiation token '%s' does not match '%s'",
                 token ? token : "(null)", MODEL_TOKEN);
        core_free(c);
        return NULL;
    }
    c->s.magic = CORE_MAGIC;
    c->s.n_reals = N_REALS;
    strncpy(c->s.token, MODEL_TOKEN, CORE_TOKEN_CHARS - 1);
    c->s.is_cs = is_cs;
    c->s.mode = MODE_INSTANTIATED;
    load_start_values(c);
    return c;
}

void core_free(Core *c) {
    if (c == NULL) return;
    free(c->instance_name);
    free(c);
}

int core_check(Core *c, const char *fname, int modes, int iface) {
    if (c == NULL) return CORE_ERROR;
    if (iface == IFACE_ME && c->s.is_cs) {
        core_log(c, CORE_ERROR, "%s: only for Model Exchange, this is a Co-Simulation instance",
                 fname);
        return CORE_ERROR;
    }
    if (iface == IFACE_CS && !c->s.is_cs) {
        core_log(c, CORE_ERROR, "%s: only for Co-Simulation, this is a Model Exchange instance",
                 fname);
        return CORE_ERROR;
    }
    if (!(c->s.mode & modes)) {
        core_log(c, CORE_ERROR, "%s: not allowed in %s", fname, mode_name(c->s.mode));
        return CORE_ERROR;
    }
    return CORE_OK;
}

int core_set_debug_logging(Core *c, int on, size_t n, const char *const categories[]) {
    size_t i;
    if (c == NULL) return CORE_ERROR;
    if (n > 0 && categories == NULL) {
        core_log(c, CORE_ERROR, "setDebugLogging: categories is NULL");
        return CORE_ERROR;
    }
    for (i = 0; i < n; i++) {
        if (categories[i] == NULL || strcmp(categories[i], LOG_CATEGORY) != 0) {
            core_log(c, CORE_ERROR, "setDebugLogging: unknown log category '%s'",
                     categories[i] ? categories[i] : "(null)");
            return CORE_ERROR;
        }
    }
    c->logging_on = on;
    return CORE_OK;
}

int core_unsupported(Core *c, const char *fname) {
    if (c == NULL) return CORE_ERROR;
    core_log(c, CORE_ERROR, "%s: not supported by this FMU", fname);
    return CORE_ERROR;
}

/* ---- evaluation of the generated functions ---------------------------------------- */

static int all_finite(const Core *c, const char *fname, const double *v, size_t n,
                      unsigned int vr0) {
    size_t i;
    for (i = 0; i < n; i++) {
        if (!isfinite(v[i])) {
            core_log(c, CORE_ERROR, "%s: %s is not finite (%g) at t = %g s", fname,
                     model_names[vr0 + i], v[i], c->s.r[VR_TIME]);
            return 0;
        }
    }
    return 1;
}

static void set_model_args(Core *c, const double *x) {
    c->arg[0] = x;
    c->arg[1] = c->s.r + VR_U;
    c->arg[2] = c->s.r + VR_P;
}

/* Derivatives and outputs are computed on demand after any change of time, states, inputs
 * or parameters. */
static int evaluate(Core *c, const char *fname) {
    if (!c->s.dirty) return CORE_OK;
    set_model_args(c, c->s.r + VR_X);
    c->res[0] = c->s.r + VR_DX;
    if (itsfmu_rhs(c->arg, c->res, c->iw, c->w, 0) != 0) {
        core_log(c, CORE_ERROR, "%s: evaluation of the derivatives failed", fname);
        return CORE_ERROR;
    }
    set_model_args(c, c->s.r + VR_X);
    c->res[0] = c->s.r + VR_Y;
    if (itsfmu_outputs(c->arg, c->res, c->iw, c->w, 0) != 0) {
        core_log(c, CORE_ERROR, "%s: evaluation of the outputs failed", fname);
        return CORE_ERROR;
    }
    if (!all_finite(c, fname, c->s.r + VR_DX, NX, VR_DX)) return CORE_ERROR;
    if (!all_finite(c, fname, c->s.r + VR_Y, NY, VR_Y)) return CORE_ERROR;
    c->s.dirty = 0;
    return CORE_OK;
}

/* ---- life cycle --------------------------------------------------------------------- */

/* `what` completes the message: setup and setTime name the time differently. */
static int set_time(Core *c, const char *what, double t) {
    if (!isfinite(t)) {
        core_log(c, CORE_ERROR, "%s %g is not finite", what, t);
        return CORE_ERROR;
    }
    c->s.r[VR_TIME] = t;
    c->s.dirty = 1;
    return CORE_OK;
}

int core_setup(Core *c, double start_time) {
    return set_time(c, "setup: start time", start_time);
}

/* For the transitions that change nothing but the mode. */
int core_enter_mode(Core *c, int mode) {
    c->s.mode = mode;
    return CORE_OK;
}

int core_exit_init(Core *c) {
    int status = evaluate(c, "exitInitializationMode");
    if (status != CORE_OK) return status;
    c->s.mode = c->s.is_cs ? MODE_STEP : MODE_EVENT;
    return CORE_OK;
}

int core_reset(Core *c) {
    c->s.mode = MODE_INSTANTIATED;
    load_start_values(c);
    return CORE_OK;
}

/* ---- variables ----------------------------------------------------------------------- */

static int settable_modes(int kind) {
    switch (kind) {
    case KIND_STATE:
    case KIND_PARAMETER: return MODE_INSTANTIATED | MODE_INIT;
    case KIND_INPUT:
        return MODE_INSTANTIATED | MODE_INIT | MODE_EVENT | MODE_CONTINUOUS | MODE_STEP;
    default: return 0;
    }
}

static int check_refs(Core *c, const char *fname, const void *vr, size_t n, const void *v,
                      size_t n_values) {
    if (n_values != n) {
        core_log(c, CORE_ERROR, "%s: %zu values for %zu scalar variables", fname, n_values, n);
        return CORE_ERROR;
    }
    if (n > 0 && (vr == NULL || v == NULL)) {
        core_log(c, CORE_ERROR, "%s: NULL array for %zu values", fname, n);
        return CORE_ERROR;
    }
    return CORE_OK;
}

int core_get_real(Core *c, const char *fname, const unsigned int vr[], size_t n, double v[],
                  size_t n_values) {
    size_t i;
    int status = check_refs(c, fname, vr, n, v, n_values);
    if (status != CORE_OK) return status;
    for (i = 0; i < n; i++) {
        if (kind_of(vr[i]) == KIND_UNKNOWN) {
            core_log(c, CORE_ERROR, "%s: unknown value reference %u", fname, vr[i]);
            return CORE_ERROR;
        }
    }
    for (i = 0; i < n; i++) {
        int kind = kind_of(vr[i]);
        if (kind == KIND_DERIVATIVE || kind == KIND_OUTPUT) {
            status = evaluate(c, fname);
            if (status != CORE_OK) return status;
            break;
        }
    }
    for (i = 0; i < n; i++) v[i] = c->s.r[vr[i]];
    return CORE_OK;
}

/* All values are checked before any is written, so a refused call changes nothing. */
int core_set_real(Core *c, const char *fname, const unsigned int vr[], size_t n,
                  const double v[], size_t n_values) {
    size_t i;
    int status = check_refs(c, fname, vr, n, v, n_values);
    if (status != CORE_OK) return status;
    for (i = 0; i < n; i++) {
        int kind = kind_of(vr[i]);
        if (kind == KIND_UNKNOWN) {
            core_log(c, CORE_ERROR, "%s: unknown value reference %u", fname, vr[i]);
            return CORE_ERROR;
        }
        if (!(settable_modes(kind) & c->s.mode)) {
            core_log(c, CORE_ERROR, "%s: %s cannot be set in %s", fname, model_names[vr[i]],
                     mode_name(c->s.mode));
            return CORE_ERROR;
        }
        if (!isfinite(v[i])) {
            core_log(c, CORE_ERROR, "%s: value %g for %s is not finite", fname, v[i],
                     model_names[vr[i]]);
            return CORE_ERROR;
        }
        if (v[i] < model_min[vr[i]] || v[i] > model_max[vr[i]]) {
            core_log(c, CORE_ERROR, "%s: value %.17g for %s is outside [%.17g, %.17g]", fname,
                     v[i], model_names[vr[i]], model_min[vr[i]], model_max[vr[i]]);
            return CORE_ERROR;
        }
    }
    for (i = 0; i < n; i++) c->s.r[vr[i]] = v[i];
    if (n > 0) c->s.dirty = 1;
    return CORE_OK;
}

/* For the variable types this FMU has none of: any value reference is unknown, and the
 * values are never read. */
int core_no_variables(Core *c, const char *fname, const unsigned int vr[], size_t n,
                      const void *v, size_t n_values) {
    (void)v;
    (void)n_values;
    if (n == 0) return CORE_OK;
    if (vr == NULL) {
        core_log(c, CORE_ERROR, "%s: NULL value reference array", fname);
        return CORE_ERROR;
    }
    core_log(c, CORE_ERROR, "%s: unknown value reference %u (no variable has this type)",
             fname, vr[0]);
    return CORE_ERROR;
}

/* ---- Model Exchange ------------------------------------------------------------------ */

int core_set_time(Core *c, double t) {
    return set_time(c, "setTime: time", t);
}

static int check_state_array(Core *c, const char *fname, const void *x, size_t n) {
    if (n != NX) {
        core_log(c, CORE_ERROR, "%s: expected %d continuous states, got %zu", fname, NX, n);
        return CORE_ERROR;
    }
    if (n > 0 && x == NULL) {
        core_log(c, CORE_ERROR, "%s: NULL array", fname);
        return CORE_ERROR;
    }
    return CORE_OK;
}

int core_set_states(Core *c, const char *fname, const double x[], size_t n) {
    int status = check_state_array(c, fname, x, n);
    if (status != CORE_OK) return status;
    if (!all_finite(c, fname, x, n, VR_X)) return CORE_ERROR;
    memcpy(c->s.r + VR_X, x, n * sizeof(double));
    c->s.dirty = 1;
    return CORE_OK;
}

static int copy_state_vector(Core *c, const char *fname, double out[], size_t n,
                             const double *from) {
    int status = check_state_array(c, fname, out, n);
    if (status == CORE_OK) memcpy(out, from, n * sizeof(double));
    return status;
}

int core_get_states(Core *c, const char *fname, double x[], size_t n) {
    return copy_state_vector(c, fname, x, n, c->s.r + VR_X);
}

/* Not copy_state_vector: the model is evaluated between the array check and the copy. */
int core_get_derivatives(Core *c, const char *fname, double dx[], size_t n) {
    int status = check_state_array(c, fname, dx, n);
    if (status == CORE_OK) status = evaluate(c, fname);
    if (status == CORE_OK) memcpy(dx, c->s.r + VR_DX, n * sizeof(double));
    return status;
}

int core_get_nominals(Core *c, const char *fname, double nominal[], size_t n) {
    return copy_state_vector(c, fname, nominal, n, model_nominal);
}

int core_get_event_indicators(Core *c, const char *fname, size_t n) {
    /* The model has no event indicators: asking for none is a valid, successful call. */
    if (n != 0) {
        core_log(c, CORE_ERROR, "%s: the model has 0 event indicators, %zu requested", fname, n);
        return CORE_ERROR;
    }
    return CORE_OK;
}

int core_update_discrete(Core *c, const char *fname) {
    return evaluate(c, fname);
}

int core_completed_step(Core *c) {
    return evaluate(c, "completedIntegratorStep");
}

/* ---- Co-Simulation ------------------------------------------------------------------- */

/* The communication step is split into whole internal steps of STEP_SIZE, the fixed step
 * the `step` function was built for. The state is committed only if every internal step
 * succeeds, so a failed doStep leaves the instance as it was. */
int core_do_step(Core *c, double t, double h) {
    double x[NX + 1], x_next[NX + 1];
    double k_real, t_now = c->s.r[VR_TIME];
    long k, i;
    if (!isfinite(t) || fabs(t - t_now) > 1e-9 * (fabs(t_now) > 1.0 ? fabs(t_now) : 1.0)) {
        core_log(c, CORE_ERROR, "doStep: communication point %.17g s differs from the FMU time"
                 " %.17g s", t, t_now);
        return CORE_ERROR;
    }
    k_real = floor(h / STEP_SIZE + 0.5);
    if (!isfinite(h) || h <= 0.0 || k_real < 1.0 || k_real > 1e15
        || fabs(h - k_real * STEP_SIZE) > 1e-9 * h) {
        core_log(c, CORE_ERROR, "doStep: communication step %.17g s is not a positive whole"
                 " multiple of the internal step %.17g s", h, (double)STEP_SIZE);
        return CORE_ERROR;
    }
    k = (long)k_real;
    memcpy(x, c->s.r + VR_X, NX * sizeof(double));
    for (i = 0; i < k; i++) {
        set_model_args(c, x);
        c->res[0] = x_next;
        if (itsfmu_step(c->arg, c->res, c->iw, c->w, 0) != 0) {
            core_log(c, CORE_ERROR, "doStep: evaluation of the step function failed");
            return CORE_ERROR;
        }
        c->s.r[VR_TIME] = t + (double)(i + 1) * STEP_SIZE; /* time in error messages */
        if (!all_finite(c, "doStep", x_next, NX, VR_X)) {
            c->s.r[VR_TIME] = t_now;
            return CORE_ERROR;
        }
        memcpy(x, x_next, NX * sizeof(double));
    }
    memcpy(c->s.r + VR_X, x, NX * sizeof(double));
    c->s.r[VR_TIME] = t + h;
    c->s.dirty = 1;
    return CORE_OK;
}

/* ---- FMU state ----------------------------------------------------------------------- */

static int valid_snapshot(const Core *c, const char *fname, const CoreSnapshot *s) {
    if (s == NULL || s->magic != CORE_MAGIC || s->n_reals != N_REALS
        || strncmp(s->token, MODEL_TOKEN, CORE_TOKEN_CHARS) != 0) {
        core_log(c, CORE_ERROR, "%s: not an FMU state of this model", fname);
        return 0;
    }
    if (s->is_cs != c->s.is_cs) {
        core_log(c, CORE_ERROR, "%s: the FMU state belongs to the other interface type", fname);
        return 0;
    }
    return 1;
}

/* An importer may pass a state it got before, to be overwritten, or none, to get a new one. */
static int state_storage(const Core *c, const char *fname, void **state) {
    if (*state == NULL) {
        *state = malloc(sizeof(CoreSnapshot));
        if (*state == NULL) {
            core_log(c, CORE_ERROR, "%s: out of memory", fname);
            return 0;
        }
        return 1;
    }
    return valid_snapshot(c, fname, (const CoreSnapshot *)*state);
}

int core_get_fmu_state(Core *c, void **state) {
    if (state == NULL) {
        core_log(c, CORE_ERROR, "getFMUState: NULL pointer");
        return CORE_ERROR;
    }
    if (!state_storage(c, "getFMUState", state)) return CORE_ERROR;
    memcpy(*state, &c->s, sizeof(CoreSnapshot));
    return CORE_OK;
}

int core_set_fmu_state(Core *c, const void *state) {
    if (!valid_snapshot(c, "setFMUState", (const CoreSnapshot *)state)) return CORE_ERROR;
    memcpy(&c->s, state, sizeof(CoreSnapshot));
    return CORE_OK;
}

int core_free_fmu_state(Core *c, void **state) {
    if (state == NULL) {
        core_log(c, CORE_ERROR, "freeFMUState: NULL pointer");
        return CORE_ERROR;
    }
    free(*state);
    *state = NULL;
    return CORE_OK;
}

int core_serialized_size(Core *c, const void *state, size_t *size) {
    if (size == NULL) {
        core_log(c, CORE_ERROR, "serializedFMUStateSize: NULL pointer");
        return CORE_ERROR;
    }
    if (!valid_snapshot(c, "serializedFMUStateSize", (const CoreSnapshot *)state))
        return CORE_ERROR;
    *size = sizeof(CoreSnapshot);
    return CORE_OK;
}

int core_serialize(Core *c, const void *state, unsigned char *bytes, size_t size) {
    if (!valid_snapshot(c, "serializeFMUState", (const CoreSnapshot *)state)) return CORE_ERROR;
    if (bytes == NULL || size < sizeof(CoreSnapshot)) {
        core_log(c, CORE_ERROR, "serializeFMUState: buffer of %zu bytes, %zu needed", size,
                 sizeof(CoreSnapshot));
        return CORE_ERROR;
    }
    memcpy(bytes, state, sizeof(CoreSnapshot));
    return CORE_OK;
}

int core_deserialize(Core *c, const unsigned char *bytes, size_t size, void **state) {
    CoreSnapshot s;
    if (bytes == NULL || state == NULL || size != sizeof(CoreSnapshot)) {
        core_log(c, CORE_ERROR, "deserializeFMUState: expected %zu bytes", sizeof(CoreSnapshot));
        return CORE_ERROR;
    }
    memcpy(&s, bytes, sizeof s);
    if (!valid_snapshot(c, "deserializeFMUState", &s)) return CORE_ERROR;
    if (!state_storage(c, "deserializeFMUState", state)) return CORE_ERROR;
    memcpy(*state, &s, sizeof s);
    return CORE_OK;
}

/* ---- directional derivatives ------------------------------------------------------ */

/* One forward sweep of the generated Jacobian-vector product: the seed is scattered into
 * the (x, u, p) direction, and the requested rows of (xdot, y) are gathered. */
int core_directional(Core *c, const unsigned int unknowns[], size_t n_unknown,
                     const unsigned int knowns[], size_t n_known, const double seed[],
                     double sensitivity[]) {
    const char *fname = "getDirectionalDerivative";
    double dz[NX + NU + NP + 1], dout[NX + NY + 1];
    size_t i;
    if ((n_unknown > 0 && (unknowns == NULL || sensitivity == NULL))
        || (n_known > 0 && (knowns == NULL || seed == NULL))) {
        core_log(c, CORE_ERROR, "%s: NULL array", fname);
        return CORE_ERROR;
    }
    memset(dz, 0, sizeof dz);
    for (i = 0; i < n_known; i++) {
        int kind = kind_of(knowns[i]);
        if (kind == KIND_STATE) dz[knowns[i] - VR_X] += seed[i];
        else if (kind == KIND_INPUT) dz[NX + knowns[i] - VR_U] += seed[i];
        else if (kind == KIND_PARAMETER) dz[NX + NU + knowns[i] - VR_P] += seed[i];
        else {
            core_log(c, CORE_ERROR, "%s: value reference %u is not a state, input or parameter",
                     fname, knowns[i]);
            return CORE_ERROR;
        }
    }
    for (i = 0; i < n_unknown; i++) {
        int kind = kind_of(unknowns[i]);
        if (kind != KIND_DERIVATIVE && kind != KIND_OUTPUT) {
            core_log(c, CORE_ERROR, "%s: value reference %u is not a derivative or output",
                     fname, unknowns[i]);
            return CORE_ERROR;
        }
    }
    set_model_args(c, c->s.r + VR_X);
    c->arg[3] = dz;
    c->res[0] = dout;
    if (itsfmu_jvp(c->arg, c->res, c->iw, c->w, 0) != 0) {
        core_log(c, CORE_ERROR, "%s: evaluation failed", fname);
        return CORE_ERROR;
    }
    for (i = 0; i < n_unknown; i++) {
        unsigned int vr = unknowns[i];
        sensitivity[i] = kind_of(vr) == KIND_DERIVATIVE ? dout[vr - VR_DX] : dout[NX + vr - VR_Y];
    }
    for (i = 0; i < n_unknown; i++) {
        if (!isfinite(sensitivity[i])) {
            core_log(c, CORE_ERROR, "%s: derivative of %s is not finite", fname,
                     model_names[unknowns[i]]);
            return CORE_ERROR;
        }
    }
    return CORE_OK;
}
