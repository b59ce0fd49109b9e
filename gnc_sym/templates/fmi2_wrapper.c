/* FMI 2.0 wrapper of gnc_sym (one file for every exported model).
 *
 * Written for gnc_sym.fmu. The model itself is CasADi-generated C plus the no-malloc call layer of
 * gnc_sym.cexport; the per-model numbers (sizes, names, start values, domains, GUID) come from
 * "gnc_model_config.h", generated next to this file. Layout of the value references
 * (one array v[] of the instance):
 *
 *   [0, NX)            continuous states xc        (causality output, initial exact)
 *   [NX, NX+ND)        sampled (discrete) states xd (held between samples)
 *   [.., +NU)          inputs u
 *   [.., +NP)          parameters p                (tunable or fixed)
 *   GNC_VR_H           the integration/sample step h (fixed parameter)
 *   [GNC_VR_Y, +NY)    outputs y = out(xc, xd, u, p)   (computed on request)
 *   [GNC_VR_DER, +NX)  derivatives der(xc) = rhs(xc, xd, u, p) (Model Exchange)
 *
 * Semantics (the same for Co-Simulation and Model Exchange): the sampled states are updated at
 * t0 + k h, xd <- sample(xc, xd, u, p); between samples dxc/dt = rhs(xc, xd, u, p). A
 * Co-Simulation step of length H runs H/h classical RK4 steps (a final shorter step when the
 * model has no sampled states and H is not a multiple of h), each followed by the sample.
 *
 * Every function checks its arguments and the state machine and returns fmi2Error with a
 * message through the logger callback (never a crash): NULL pointers, unknown value
 * references, non-finite numbers, parameters outside their domain, a state that becomes
 * NaN/Inf during a step.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"
#include "gnc_model_config.h"

#define GNC_NV (GNC_NX + GNC_ND + GNC_NU + GNC_NP + 1)
#define GNC_VR_XD (GNC_NX)
#define GNC_VR_U (GNC_NX + GNC_ND)
#define GNC_VR_P (GNC_NX + GNC_ND + GNC_NU)
#define GNC_VR_H (GNC_NX + GNC_ND + GNC_NU + GNC_NP)
#define GNC_VR_Y (GNC_VR_H + 1)
#define GNC_VR_DER (GNC_VR_Y + GNC_NY)
#define GNC_NVR (GNC_VR_DER + GNC_NX)
#define GNC_DIM(n) ((n) > 0 ? (n) : 1)
/* Most internal steps one fmi2DoStep may take: a communication step of 1e11 s with h = 0.1 s
 * (or a start value h = 1e-9) is refused at once with a message instead of hanging the host. */
#ifndef GNC_MAX_STEPS_PER_DOSTEP
#define GNC_MAX_STEPS_PER_DOSTEP 10000000L
#endif

enum { ST_INSTANTIATED, ST_INIT, ST_STEP, ST_EVENT, ST_CONT, ST_TERMINATED, ST_ERROR };

typedef struct {
    fmi2CallbackFunctions cb;
    char name[128];
    fmi2Type kind;
    int state;
    int logging;
    double t0, t, t_next;
    long n_samples;
    int rules_dirty;
    double v[GNC_NV];
    double y[GNC_DIM(GNC_NY)];
    double der[GNC_DIM(GNC_NX)];
} Inst;

static void gnc_log(Inst *c, fmi2Status status, const char *category, const char *fmt, ...)
{
    char msg[512];
    size_t i;
    va_list ap;
    if (!c || !c->cb.logger) return;
    if (status == fmi2OK && !c->logging) return;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    for (i = 0; msg[i]; ++i)
        if (msg[i] == '%') msg[i] = ' '; /* the message is passed as a format string */
    c->cb.logger(c->cb.componentEnvironment, c->name, status, category, msg);
}

#define FAIL(c, ...) (gnc_log((c), fmi2Error, "logStatusError", __VA_ARGS__), fmi2Error)

static const char *domain_rule(int d)
{
    switch (d) {
    case 1: return "must be > 0";
    case 2: return "must be >= 0";
    case 3: return "must be != 0";
    default: return "must be a real number";
    }
}

static int domain_ok(int d, double x)
{
    switch (d) {
    case 1: return x > 0;
    case 2: return x >= 0;
    case 3: return x != 0;
    default: return 1;
    }
}

/* ------------------------------------------------------------------ model calls */
#define XC(c) ((c)->v)
#define XD(c) ((c)->v + GNC_VR_XD)
#define UU(c) ((c)->v + GNC_VR_U)
#define PP(c) ((c)->v + GNC_VR_P)

static int all_finite(const double *a, int n, int *bad)
{
    int i;
    for (i = 0; i < n; ++i)
        if (!isfinite(a[i])) { *bad = i; return 0; }
    return 1;
}

static fmi2Status check_rules(Inst *c)
{
#if GNC_NR > 0
    const double *arg[1];
    double cv[GNC_NR], *res[1];
    int i;
    arg[0] = PP(c);
    res[0] = cv;
    if (GNC_CHECK(arg, res)) return FAIL(c, "parameter check failed");
    for (i = 0; i < GNC_NR; ++i)
        if (!(cv[i] > 0))
            return FAIL(c, "parameter '%s': %s", GNC_RULE_NAME[i], GNC_RULE_TEXT[i]);
#endif
    c->rules_dirty = 0;
    return fmi2OK;
}

static fmi2Status ready(Inst *c, const char *fn)
{
    (void)fn;
    if (c->rules_dirty) return check_rules(c); /* logs the parameter and its rule */
    return fmi2OK;
}

static fmi2Status eval_rhs(Inst *c, double *der)
{
    const double *arg[4];
    double *res[1];
    int bad;
    arg[0] = XC(c); arg[1] = XD(c); arg[2] = UU(c); arg[3] = PP(c);
    res[0] = der;
    if (GNC_NX == 0) return fmi2OK;
    if (GNC_RHS(arg, res)) return FAIL(c, "evaluation of the derivatives failed");
    if (!all_finite(der, GNC_NX, &bad))
        return FAIL(c, "t = %g: derivative of state '%s' is not finite", c->t, GNC_NAMES[bad]);
    return fmi2OK;
}

static fmi2Status eval_out(Inst *c)
{
#if GNC_NY > 0
    const double *arg[4];
    double *res[1];
    int bad;
    arg[0] = XC(c); arg[1] = XD(c); arg[2] = UU(c); arg[3] = PP(c);
    res[0] = c->y;
    if (GNC_OUT(arg, res)) return FAIL(c, "evaluation of the outputs failed");
    if (!all_finite(c->y, GNC_NY, &bad))
        return FAIL(c, "t = %g: output '%s' is not finite", c->t, GNC_NAMES[GNC_VR_Y + bad]);
#else
    (void)c;
#endif
    return fmi2OK;
}

static fmi2Status do_sample(Inst *c)
{
#if GNC_ND > 0
    const double *arg[4];
    double xd[GNC_ND], *res[1];
    int bad;
    arg[0] = XC(c); arg[1] = XD(c); arg[2] = UU(c); arg[3] = PP(c);
    res[0] = xd;
    if (GNC_SAMPLE(arg, res)) return FAIL(c, "evaluation of the sampled update failed");
    if (!all_finite(xd, GNC_ND, &bad))
        return FAIL(c, "t = %g: sampled state '%s' is not finite", c->t, GNC_NAMES[GNC_VR_XD + bad]);
    memcpy(XD(c), xd, sizeof xd);
    c->n_samples += 1;
    c->t_next = c->t0 + (double)c->n_samples * c->v[GNC_VR_H];
#else
    (void)c;
#endif
    return fmi2OK;
}

/* One RK4 step of length h (and the sample after it), committed only if every value is finite. */
static fmi2Status one_step(Inst *c, double h)
{
    const double *arg[5];
    double xc[GNC_DIM(GNC_NX)], xd[GNC_DIM(GNC_ND)], *res[2];
    int bad;
    arg[0] = XC(c); arg[1] = XD(c); arg[2] = UU(c); arg[3] = PP(c); arg[4] = &h;
    res[0] = xc; res[1] = xd;
    if (GNC_STEP(arg, res)) return FAIL(c, "evaluation of the step failed");
    if (!all_finite(xc, GNC_NX, &bad))
        return FAIL(c, "t = %g: state '%s' became NaN/Inf during the step", c->t, GNC_NAMES[bad]);
    if (!all_finite(xd, GNC_ND, &bad))
        return FAIL(c, "t = %g: sampled state '%s' became NaN/Inf", c->t, GNC_NAMES[GNC_VR_XD + bad]);
    if (GNC_NX > 0) memcpy(XC(c), xc, sizeof(double) * GNC_NX);
    if (GNC_ND > 0) memcpy(XD(c), xd, sizeof(double) * GNC_ND);
    return fmi2OK;
}

/* ------------------------------------------------------------------ common functions */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

static Inst *inst(fmi2Component c) { return (Inst *)c; }

#define CHECK_C(c) do { if (!(c)) return fmi2Error; } while (0)
#define CHECK_NOT_ERROR(c, fn) do { if ((c)->state == ST_ERROR) return FAIL((c), "%s: the instance is in the error state; reset it", fn); } while (0)

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    CHECK_C(c);
    if (nCategories > 0 && !categories) return FAIL(inst(c), "fmi2SetDebugLogging: categories is NULL");
    inst(c)->logging = loggingOn ? 1 : 0;
    return fmi2OK;
}

static void set_defaults(Inst *c)
{
    memcpy(c->v, GNC_START, sizeof(double) * GNC_NV);
    c->t0 = c->t = 0.0;
    c->t_next = 0.0;
    c->n_samples = 0;
    c->rules_dirty = 1;
    c->state = ST_INSTANTIATED;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    Inst *c;
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions || !functions->allocateMemory || !functions->freeMemory) return NULL;
    if (!instanceName || !fmuGUID) return NULL;
    if (strcmp(fmuGUID, GNC_GUID) != 0) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error,
                              "logStatusError", "wrong GUID (the modelDescription.xml does not belong to this binary)");
        return NULL;
    }
    if ((GNC_KIND == 0 && fmuType != fmi2CoSimulation) || (GNC_KIND == 1 && fmuType != fmi2ModelExchange)) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error,
                              "logStatusError", "this FMU does not support the requested FMI type");
        return NULL;
    }
    c = (Inst *)functions->allocateMemory(1, sizeof(Inst));
    if (!c) return NULL;
    c->cb = *functions;
    strncpy(c->name, instanceName, sizeof c->name - 1);
    c->name[sizeof c->name - 1] = '\0';
    c->kind = fmuType;
    c->logging = loggingOn ? 1 : 0;
    set_defaults(c);
    return c;
}

void fmi2FreeInstance(fmi2Component c)
{
    if (c) inst(c)->cb.freeMemory(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    (void)toleranceDefined; (void)tolerance;
    CHECK_C(c);
    if (inst(c)->state != ST_INSTANTIATED)
        return FAIL(inst(c), "fmi2SetupExperiment: only allowed after fmi2Instantiate or fmi2Reset");
    if (!isfinite(startTime)) return FAIL(inst(c), "fmi2SetupExperiment: startTime is not finite");
    if (stopTimeDefined && !(stopTime >= startTime))
        return FAIL(inst(c), "fmi2SetupExperiment: stopTime %g is before startTime %g", stopTime, startTime);
    inst(c)->t0 = inst(c)->t = inst(c)->t_next = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    CHECK_C(c);
    if (inst(c)->state != ST_INSTANTIATED)
        return FAIL(inst(c), "fmi2EnterInitializationMode: only allowed after fmi2Instantiate or fmi2Reset");
    /* start values set since fmi2Instantiate: domains, rules and ranges checked now */
    if (!(isfinite(inst(c)->v[GNC_VR_H]) && inst(c)->v[GNC_VR_H] > 0))
        return FAIL(inst(c), "fmi2EnterInitializationMode: parameter '%s' (the step) must be a finite number > 0 (got %g)",
                    GNC_NAMES[GNC_VR_H], inst(c)->v[GNC_VR_H]);
    if (check_rules(inst(c)) != fmi2OK) return fmi2Error;
    inst(c)->state = ST_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    Inst *s;
    fmi2Status st;
    CHECK_C(c);
    s = inst(c);
    if (s->state != ST_INIT) return FAIL(s, "fmi2ExitInitializationMode: not in initialization mode");
    st = check_rules(s);
    if (st != fmi2OK) return st;
    s->n_samples = 0;
    s->t_next = s->t0;
    gnc_log(s, fmi2OK, "logAll", "%s initialized at t = %g: %d states, %d sampled states, %d inputs, "
            "%d parameters, %d outputs, h = %g", GNC_MODEL_NAME, s->t0, GNC_NX, GNC_ND, GNC_NU, GNC_NP,
            GNC_NY, s->v[GNC_VR_H]);
    if (s->kind == fmi2CoSimulation) {
        if (GNC_ND > 0) {
            st = do_sample(s); /* the sample at t0; later ones end every RK4 step */
            if (st != fmi2OK) { s->state = ST_ERROR; return st; }
        }
        s->state = ST_STEP;
    } else {
        s->state = ST_EVENT; /* the importer's fmi2NewDiscreteStates takes the sample at t0 */
    }
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    CHECK_C(c);
    inst(c)->state = ST_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    CHECK_C(c);
    set_defaults(inst(c));
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    Inst *s;
    size_t i;
    int need_y = 0, need_der = 0;
    fmi2Status st;
    CHECK_C(c);
    s = inst(c);
    if (nvr == 0) return fmi2OK;
    if (!vr || !value) return FAIL(s, "fmi2GetReal: vr or value is NULL");
    for (i = 0; i < nvr; ++i) {
        long r = (long)vr[i];
        /* a Co-Simulation FMU describes no der(x) variables: their references are unknown there */
        if (r >= GNC_NVR || (s->kind == fmi2CoSimulation && r >= GNC_VR_DER))
            return FAIL(s, "fmi2GetReal: unknown value reference %u", (unsigned)vr[i]);
        if (r >= GNC_VR_DER) need_der = 1;
        else if (r >= GNC_VR_Y) need_y = 1;
    }
    if ((need_y || need_der) && s->state == ST_INSTANTIATED)
        return FAIL(s, "fmi2GetReal: outputs and derivatives are computed from initialization mode on");
    if (need_y || need_der) {
        st = ready(s, "fmi2GetReal");
        if (st != fmi2OK) return st;
    }
    if (need_y && (st = eval_out(s)) != fmi2OK) return st;
    if (need_der && (st = eval_rhs(s, s->der)) != fmi2OK) return st;
    for (i = 0; i < nvr; ++i) {
        long r = (long)vr[i];
        if (r < GNC_NV) value[i] = s->v[r];
        else if (r < GNC_VR_DER) value[i] = s->y[r - GNC_VR_Y];
        else value[i] = s->der[r - GNC_VR_DER];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    Inst *s;
    size_t i;
    CHECK_C(c);
    s = inst(c);
    if (nvr == 0) return fmi2OK;
    if (!vr || !value) return FAIL(s, "fmi2SetReal: vr or value is NULL");
    CHECK_NOT_ERROR(s, "fmi2SetReal");
    /* decide for every element before changing any */
    for (i = 0; i < nvr; ++i) {
        long r = (long)vr[i];
        int before_init = s->state == ST_INSTANTIATED || s->state == ST_INIT;
        if (r >= GNC_NV)
            return FAIL(s, "fmi2SetReal: value reference %u is not settable%s%s", (unsigned)r,
                        r < GNC_NVR ? " (variable '" : "",
                        r < GNC_NVR ? GNC_NAMES[r] : "");
        if (!isfinite(value[i]))
            return FAIL(s, "variable '%s': must be a finite number (got %g)", GNC_NAMES[r], value[i]);
        if (r < GNC_VR_U && !before_init)
            return FAIL(s, "variable '%s': a state is set only before the end of initialization", GNC_NAMES[r]);
        if (r >= GNC_VR_P && r < GNC_VR_H) {
            int k = (int)(r - GNC_VR_P);
            if (!domain_ok(GNC_DOMAIN[k], value[i]))
                return FAIL(s, "parameter '%s': %s (got %g)", GNC_NAMES[r], domain_rule(GNC_DOMAIN[k]), value[i]);
            if (GNC_FIXED[k] && !before_init)
                return FAIL(s, "parameter '%s': fixed, set only before the end of initialization", GNC_NAMES[r]);
        }
        if (r == GNC_VR_H) {
            if (!(value[i] > 0))
                return FAIL(s, "parameter '%s': must be > 0 (got %g)", GNC_NAMES[r], value[i]);
            if (!before_init)
                return FAIL(s, "parameter '%s': fixed, set only before the end of initialization", GNC_NAMES[r]);
        }
    }
    for (i = 0; i < nvr; ++i) {
        s->v[vr[i]] = value[i];
        if ((long)vr[i] >= GNC_VR_P) s->rules_dirty = 1;
    }
    return fmi2OK;
}

static fmi2Status no_such(fmi2Component c, size_t nvr, const char *fn)
{
    CHECK_C(c);
    if (nvr == 0) return fmi2OK;
    return FAIL(inst(c), "%s: this FMU has no variables of that type", fn);
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{ (void)vr; (void)value; return no_such(c, nvr, "fmi2GetInteger"); }
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{ (void)vr; (void)value; return no_such(c, nvr, "fmi2GetBoolean"); }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{ (void)vr; (void)value; return no_such(c, nvr, "fmi2GetString"); }
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{ (void)vr; (void)value; return no_such(c, nvr, "fmi2SetInteger"); }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{ (void)vr; (void)value; return no_such(c, nvr, "fmi2SetBoolean"); }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{ (void)vr; (void)value; return no_such(c, nvr, "fmi2SetString"); }

static fmi2Status unsupported(fmi2Component c, const char *fn)
{
    CHECK_C(c);
    return FAIL(inst(c), "%s is not supported by this FMU", fn);
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{ (void)FMUstate; return unsupported(c, "fmi2GetFMUstate"); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{ (void)FMUstate; return unsupported(c, "fmi2SetFMUstate"); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{ (void)FMUstate; return unsupported(c, "fmi2FreeFMUstate"); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{ (void)FMUstate; (void)size; return unsupported(c, "fmi2SerializedFMUstateSize"); }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size)
{ (void)FMUstate; (void)serializedState; (void)size; return unsupported(c, "fmi2SerializeFMUstate"); }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size, fmi2FMUstate *FMUstate)
{ (void)FMUstate; (void)serializedState; (void)size; return unsupported(c, "fmi2DeSerializeFMUstate"); }

/* d(der, y)/d(xc, u) . dv from the exact (CasADi) Jacobian J, dense column-major
   (GNC_NX + GNC_NY) x (GNC_NX + GNC_NU). */
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
#if GNC_HAS_JAC
    Inst *s;
    const double *arg[4];
    double J[GNC_DIM((GNC_NX + GNC_NY) * (GNC_NX + GNC_NU))], *res[1];
    size_t i, j;
    fmi2Status st;
    CHECK_C(c);
    s = inst(c);
    if ((nUnknown && (!vUnknown_ref || !dvUnknown)) || (nKnown && (!vKnown_ref || !dvKnown)))
        return FAIL(s, "fmi2GetDirectionalDerivative: NULL argument");
    if (s->state == ST_INSTANTIATED) return FAIL(s, "fmi2GetDirectionalDerivative: not initialized");
    if ((st = ready(s, "fmi2GetDirectionalDerivative")) != fmi2OK) return st;
    for (i = 0; i < nKnown; ++i) {
        long r = (long)vKnown_ref[i];
        if (!(r < GNC_NX || (r >= GNC_VR_U && r < GNC_VR_P)))
            return FAIL(s, "fmi2GetDirectionalDerivative: known %u is not a state or an input", (unsigned)r);
        if (!isfinite(dvKnown[i])) return FAIL(s, "fmi2GetDirectionalDerivative: dvKnown[%u] is not finite", (unsigned)i);
    }
    for (i = 0; i < nUnknown; ++i) {
        long r = (long)vUnknown_ref[i];
        if (!(r >= GNC_VR_Y && r < GNC_NVR))
            return FAIL(s, "fmi2GetDirectionalDerivative: unknown %u is not an output or a derivative", (unsigned)r);
    }
    arg[0] = XC(s); arg[1] = XD(s); arg[2] = UU(s); arg[3] = PP(s);
    res[0] = J;
    if (GNC_JAC(arg, res)) return FAIL(s, "evaluation of the Jacobian failed");
    for (i = 0; i < nUnknown; ++i) {
        long r = (long)vUnknown_ref[i];
        size_t row = r >= GNC_VR_DER ? (size_t)(r - GNC_VR_DER) : (size_t)(GNC_NX + r - GNC_VR_Y);
        double acc = 0.0;
        for (j = 0; j < nKnown; ++j) {
            long k = (long)vKnown_ref[j];
            size_t col = k < GNC_NX ? (size_t)k : (size_t)(GNC_NX + k - GNC_VR_U);
            acc += J[row + (size_t)(GNC_NX + GNC_NY) * col] * dvKnown[j];
        }
        dvUnknown[i] = acc;
    }
    return fmi2OK;
#else
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    return unsupported(c, "fmi2GetDirectionalDerivative");
#endif
}

/* ------------------------------------------------------------------ Model Exchange */
fmi2Status fmi2EnterEventMode(fmi2Component c)
{
    CHECK_C(c);
    CHECK_NOT_ERROR(inst(c), "fmi2EnterEventMode");
    if (inst(c)->kind != fmi2ModelExchange) return FAIL(inst(c), "fmi2EnterEventMode: Model Exchange only");
    inst(c)->state = ST_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info)
{
    Inst *s;
    fmi2Status st;
    CHECK_C(c);
    s = inst(c);
    if (!info) return FAIL(s, "fmi2NewDiscreteStates: eventInfo is NULL");
    if (s->state != ST_EVENT) return FAIL(s, "fmi2NewDiscreteStates: not in event mode");
    if ((st = ready(s, "fmi2NewDiscreteStates")) != fmi2OK) return st;
    if (GNC_ND > 0 && s->t >= s->t_next - 1e-9 * (fabs(s->t_next) > 1.0 ? fabs(s->t_next) : 1.0)) {
        st = do_sample(s);
        if (st != fmi2OK) { s->state = ST_ERROR; return st; }
    }
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = fmi2False;
    info->nextEventTimeDefined = GNC_ND > 0 ? fmi2True : fmi2False;
    info->nextEventTime = GNC_ND > 0 ? s->t_next : 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c)
{
    CHECK_C(c);
    if (inst(c)->state != ST_EVENT) return FAIL(inst(c), "fmi2EnterContinuousTimeMode: not in event mode");
    inst(c)->state = ST_CONT;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_C(c);
    if (!enterEventMode || !terminateSimulation) return FAIL(inst(c), "fmi2CompletedIntegratorStep: NULL argument");
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time)
{
    CHECK_C(c);
    if (!isfinite(time)) return FAIL(inst(c), "fmi2SetTime: time is not finite");
    inst(c)->t = time;
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx)
{
    int bad;
    CHECK_C(c);
    if (nx != (size_t)GNC_NX) return FAIL(inst(c), "fmi2SetContinuousStates: nx = %u, the model has %d states", (unsigned)nx, GNC_NX);
    if (nx == 0) return fmi2OK;
    if (!x) return FAIL(inst(c), "fmi2SetContinuousStates: x is NULL");
    if (!all_finite(x, GNC_NX, &bad)) return FAIL(inst(c), "fmi2SetContinuousStates: state '%s' is not finite", GNC_NAMES[bad]);
    memcpy(XC(inst(c)), x, sizeof(double) * nx);
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx)
{
    fmi2Status st;
    CHECK_C(c);
    if (nx != (size_t)GNC_NX) return FAIL(inst(c), "fmi2GetDerivatives: nx = %u, the model has %d states", (unsigned)nx, GNC_NX);
    if (nx == 0) return fmi2OK;
    if (!derivatives) return FAIL(inst(c), "fmi2GetDerivatives: derivatives is NULL");
    if ((st = ready(inst(c), "fmi2GetDerivatives")) != fmi2OK) return st;
    return eval_rhs(inst(c), derivatives);
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni)
{
    (void)eventIndicators;
    CHECK_C(c);
    if (ni != 0) return FAIL(inst(c), "fmi2GetEventIndicators: the model has no event indicators");
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx)
{
    CHECK_C(c);
    if (nx != (size_t)GNC_NX) return FAIL(inst(c), "fmi2GetContinuousStates: nx = %u, the model has %d states", (unsigned)nx, GNC_NX);
    if (nx == 0) return fmi2OK;
    if (!x) return FAIL(inst(c), "fmi2GetContinuousStates: x is NULL");
    memcpy(x, XC(inst(c)), sizeof(double) * nx);
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx)
{
    size_t i;
    CHECK_C(c);
    if (nx != (size_t)GNC_NX) return FAIL(inst(c), "fmi2GetNominalsOfContinuousStates: wrong nx");
    if (nx && !x_nominal) return FAIL(inst(c), "fmi2GetNominalsOfContinuousStates: NULL argument");
    for (i = 0; i < nx; ++i) x_nominal[i] = 1.0;
    return fmi2OK;
}

/* ------------------------------------------------------------------ Co-Simulation */
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{ (void)vr; (void)nvr; (void)order; (void)value; return unsupported(c, "fmi2SetRealInputDerivatives"); }

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{ (void)vr; (void)nvr; (void)order; (void)value; return unsupported(c, "fmi2GetRealOutputDerivatives"); }

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    Inst *s;
    double h, H, n_real, rest;
    long n, i;
    fmi2Status st;
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK_C(c);
    s = inst(c);
    if (s->kind != fmi2CoSimulation) return FAIL(s, "fmi2DoStep: Co-Simulation only");
    if (s->state != ST_STEP) return FAIL(s, "fmi2DoStep: the FMU is not initialized (or is terminated or in error)");
    if (!isfinite(currentCommunicationPoint) || !isfinite(communicationStepSize) || !(communicationStepSize > 0))
        return FAIL(s, "fmi2DoStep: communicationStepSize must be a finite number > 0 (got %g)", communicationStepSize);
    if (fabs(currentCommunicationPoint - s->t) > 1e-9 * (fabs(s->t) > 1.0 ? fabs(s->t) : 1.0))
        return FAIL(s, "fmi2DoStep: currentCommunicationPoint %.17g differs from the FMU's time %.17g",
                    currentCommunicationPoint, s->t);
    if ((st = ready(s, "fmi2DoStep")) != fmi2OK) return st;
    h = s->v[GNC_VR_H];
    H = communicationStepSize;
    n_real = floor(H / h + 1e-9);
    if (!(n_real <= (double)GNC_MAX_STEPS_PER_DOSTEP))
        return FAIL(s, "fmi2DoStep: communicationStepSize %g needs %.3g internal steps of h = %g; at most %ld "
                    "per call (call fmi2DoStep with shorter steps)", H, n_real, h, (long)GNC_MAX_STEPS_PER_DOSTEP);
    n = (long)n_real;
    rest = H - (double)n * h;
    if (fabs(rest) <= 1e-9 * H) rest = 0.0;
    if (GNC_ND > 0 && rest != 0.0)
        return FAIL(s, "fmi2DoStep: communicationStepSize %g must be a multiple of the sample step h = %g", H, h);
    for (i = 0; i < n; ++i) {
        st = one_step(s, h);
        if (st != fmi2OK) { s->state = ST_ERROR; return st; }
        s->t = currentCommunicationPoint + (double)(i + 1) * h;
    }
    if (rest > 0.0) {
        st = one_step(s, rest);
        if (st != fmi2OK) { s->state = ST_ERROR; return st; }
    }
    s->t = currentCommunicationPoint + H;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) { return unsupported(c, "fmi2CancelStep"); }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *value)
{ (void)k; (void)value; return unsupported(c, "fmi2GetStatus"); }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *value)
{
    CHECK_C(c);
    if (k == fmi2LastSuccessfulTime && value) { *value = inst(c)->t; return fmi2OK; }
    return unsupported(c, "fmi2GetRealStatus");
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *value)
{ (void)k; (void)value; return unsupported(c, "fmi2GetIntegerStatus"); }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *value)
{ (void)k; (void)value; return unsupported(c, "fmi2GetBooleanStatus"); }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *value)
{ (void)k; (void)value; return unsupported(c, "fmi2GetStringStatus"); }
