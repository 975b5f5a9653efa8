/* FMI 2.0 Model Exchange and Co-Simulation wrapper of iehec-ocp.
 *
 * The model is xdot = f(x, u, p), y = h(x, u, p) in C code that CasADi
 * generated from the toolkit's symbolic model (model_functions_*.c); this file
 * only stores the variables, calls those functions and, for Co-Simulation,
 * the embedded Rodas3 solver (cs_solver.c).  Sizes, value references, start
 * values and the GUID are in the generated model_config.h.
 *
 * Value references, in blocks: states [VR_X, VR_DX), derivatives [VR_DX, VR_U),
 * inputs [VR_U, VR_P), parameters [VR_P, VR_Y), outputs [VR_Y, VR_K),
 * constants [VR_K, VR_S), solver settings [VR_S, VR_END).
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "iehec_fmi2.h"
#define MODEL_CONFIG_DATA
#include "model_config.h"
#if HAS_CS
#include "cs_solver.h"
#endif

enum { MODE_INSTANTIATED, MODE_INIT, MODE_EVENT, MODE_CONTINUOUS, MODE_STEP, MODE_TERMINATED, MODE_ERROR };

/* Everything fmi2GetFMUstate saves. */
typedef struct {
    double time;
    double x[IEHEC_ALLOC(NX)];
    double u[IEHEC_ALLOC(NU)];
    double p[IEHEC_ALLOC(NP)];
    double s[IEHEC_ALLOC(NS)];
    double h_next;
    int mode;
} Snapshot;

typedef struct {
    Snapshot st;
    fmi2Type type;
    char* name;
    fmi2CallbackFunctions cb;
    int logging;
    double dx[IEHEC_ALLOC(NX)];
    double y[IEHEC_ALLOC(NY)];
    int dx_valid, y_valid;
    const casadi_real* arg[IEHEC_ALLOC(SZ_ARG)];
    casadi_real* res[IEHEC_ALLOC(SZ_RES)];
    casadi_int iw[IEHEC_ALLOC(SZ_IW)];
    casadi_real w[IEHEC_ALLOC(SZ_W)];
    double seed[IEHEC_ALLOC(NX + NU + NP)];
    double sens[IEHEC_ALLOC(NX + NY)];
#if HAS_CS
    cs_solver solver;
#endif
} Instance;

static void logmsg(Instance* m, fmi2Status status, const char* category, const char* fmt, ...) {
    char buf[512];
    va_list ap;
    if (m == NULL || m->cb.logger == NULL) return;
    if (status == fmi2OK && !m->logging) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    m->cb.logger(m->cb.componentEnvironment, m->name, status, category, "%s", buf);
}

static fmi2Status fail(Instance* m, const char* fmt, ...) {
    char buf[512];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    logmsg(m, fmi2Error, "logStatusError", "%s", buf);
    return fmi2Error;
}

static void set_start_values(Instance* m) {
    m->st.time = 0.0;
    memcpy(m->st.x, X_START, sizeof m->st.x);
    memcpy(m->st.u, U_START, sizeof m->st.u);
    memcpy(m->st.p, P_START, sizeof m->st.p);
    memcpy(m->st.s, S_START, sizeof m->st.s);
    m->st.h_next = 0.0;
    m->dx_valid = m->y_valid = 0;
}

static int eval_rhs(Instance* m, const double* x, double* dx) {
    m->arg[0] = x;
    m->arg[1] = m->st.u;
    m->arg[2] = m->st.p;
    m->res[0] = dx;
    return MODEL_F(m->arg, m->res, m->iw, m->w, 0);
}

static int ensure_dx(Instance* m) {
    if (m->dx_valid) return 0;
    if (eval_rhs(m, m->st.x, m->dx)) return -1;
    for (int i = 0; i < NX; i++) {
        if (!isfinite(m->dx[i])) {
            fail(m, "non-finite derivative %s at t = %.9g s", VAR_NAME(VR_DX + i), m->st.time);
            return -1;
        }
    }
    m->dx_valid = 1;
    return 0;
}

static int ensure_y(Instance* m) {
    if (m->y_valid) return 0;
    m->arg[0] = m->st.x;
    m->arg[1] = m->st.u;
    m->arg[2] = m->st.p;
    m->res[0] = m->y;
    if (MODEL_H(m->arg, m->res, m->iw, m->w, 0)) return -1;
    m->y_valid = 1;
    return 0;
}

#if HAS_CS
static int cs_rhs(void* ctx, const double* x, double* xdot) { return eval_rhs((Instance*)ctx, x, xdot); }

static int cs_jac(void* ctx, const double* x, double* jac) {
    Instance* m = (Instance*)ctx;
    m->arg[0] = x;
    m->arg[1] = m->st.u;
    m->arg[2] = m->st.p;
    m->res[0] = jac;
    return MODEL_JAC(m->arg, m->res, m->iw, m->w, 0);
}
#endif

#define INSTANCE(c)                      \
    Instance* m = (Instance*)(c);        \
    if (m == NULL) return fmi2Error;

/* ---- common functions ---------------------------------------------------- */

FMI2_Export const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

FMI2_Export const char* fmi2GetVersion(void) { return fmi2Version; }

FMI2_Export fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                                           const fmi2String categories[]) {
    INSTANCE(c)
    (void)nCategories;
    (void)categories;
    m->logging = loggingOn ? 1 : 0;
    return fmi2OK;
}

FMI2_Export fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                          fmi2String fmuResourceLocation, const fmi2CallbackFunctions* functions,
                                          fmi2Boolean visible, fmi2Boolean loggingOn) {
    Instance* m;
    (void)fmuResourceLocation;
    (void)visible;
    if (functions == NULL || instanceName == NULL) return NULL;
    if (fmuGUID == NULL || strcmp(fmuGUID, MODEL_GUID) != 0) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError",
                              "GUID %s does not match this binary's %s", fmuGUID ? fmuGUID : "(null)", MODEL_GUID);
        return NULL;
    }
    if ((fmuType == fmi2ModelExchange && !HAS_ME) || (fmuType == fmi2CoSimulation && !HAS_CS)) {
        if (functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError",
                              "this FMU does not provide %s", fmuType == fmi2ModelExchange ? "Model Exchange"
                                                                                          : "Co-Simulation");
        return NULL;
    }
    m = (Instance*)calloc(1, sizeof(Instance));
    if (m == NULL) return NULL;
    m->name = (char*)malloc(strlen(instanceName) + 1);
    if (m->name == NULL) {
        free(m);
        return NULL;
    }
    strcpy(m->name, instanceName);
    m->cb = *functions;
    m->type = fmuType;
    m->logging = loggingOn ? 1 : 0;
    set_start_values(m);
    m->st.mode = MODE_INSTANTIATED;
    return m;
}

FMI2_Export void fmi2FreeInstance(fmi2Component c) {
    Instance* m = (Instance*)c;
    if (m == NULL) return;
    free(m->name);
    free(m);
}

FMI2_Export fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                                           fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    INSTANCE(c)
    (void)stopTimeDefined;
    (void)stopTime;
    m->st.time = startTime;
    if (NS > 0 && toleranceDefined && tolerance > 0.0) m->st.s[0] = tolerance;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    INSTANCE(c)
    m->st.mode = MODE_INIT;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    INSTANCE(c)
    m->st.mode = m->type == fmi2CoSimulation ? MODE_STEP : MODE_EVENT;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2Terminate(fmi2Component c) {
    INSTANCE(c)
#if HAS_CS
    if (m->type == fmi2CoSimulation)
        logmsg(m, fmi2OK, "logStatusOK", "Rodas3: %ld steps, %ld rejected, %ld Jacobians", m->solver.steps,
               m->solver.rejected, m->solver.jacobians);
#endif
    m->st.mode = MODE_TERMINATED;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2Reset(fmi2Component c) {
    INSTANCE(c)
    set_start_values(m);
    m->st.mode = MODE_INSTANTIATED;
    return fmi2OK;
}

/* ---- getting and setting values ------------------------------------------ */

FMI2_Export fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    INSTANCE(c)
    for (size_t k = 0; k < nvr; k++) {
        fmi2ValueReference r = vr[k];
        if (r < VR_DX) {
            value[k] = m->st.x[r - VR_X];
        } else if (r < VR_U) {
            if (ensure_dx(m)) return fmi2Error;
            value[k] = m->dx[r - VR_DX];
        } else if (r < VR_P) {
            value[k] = m->st.u[r - VR_U];
        } else if (r < VR_Y) {
            value[k] = m->st.p[r - VR_P];
        } else if (r < VR_K) {
            if (ensure_y(m)) return fmi2Error;
            value[k] = m->y[r - VR_Y];
        } else if (r < VR_S) {
            value[k] = K_VALUE[r - VR_K];
        } else if (r < VR_END) {
            value[k] = m->st.s[r - VR_S];
        } else {
            return fail(m, "unknown value reference %u", r);
        }
    }
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                   const fmi2Real value[]) {
    INSTANCE(c)
    for (size_t k = 0; k < nvr; k++) {
        fmi2ValueReference r = vr[k];
        if (r < VR_DX) {
            m->st.x[r - VR_X] = value[k];
        } else if (r >= VR_U && r < VR_P) {
            m->st.u[r - VR_U] = value[k];
        } else if (r >= VR_P && r < VR_Y) {
            m->st.p[r - VR_P] = value[k];
        } else if (r >= VR_S && r < VR_END) {
            m->st.s[r - VR_S] = value[k];
        } else if (r < VR_END) {
            return fail(m, "%s cannot be set (a derivative, output or constant); value %g", VAR_NAME(r), value[k]);
        } else {
            return fail(m, "unknown value reference %u", r);
        }
    }
    m->dx_valid = m->y_valid = 0;
    return fmi2OK;
}

static fmi2Status no_variables(fmi2Component c, size_t nvr, const char* type) {
    INSTANCE(c)
    if (nvr == 0) return fmi2OK;
    return fail(m, "this FMU has no %s variables (%lu requested)", type, (unsigned long)nvr);
}

FMI2_Export fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      fmi2Integer value[]) {
    (void)vr;
    (void)value;
    return no_variables(c, nvr, "Integer");
}

FMI2_Export fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      fmi2Boolean value[]) {
    (void)vr;
    (void)value;
    return no_variables(c, nvr, "Boolean");
}

FMI2_Export fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                     fmi2String value[]) {
    (void)vr;
    (void)value;
    return no_variables(c, nvr, "String");
}

FMI2_Export fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      const fmi2Integer value[]) {
    (void)vr;
    (void)value;
    return no_variables(c, nvr, "Integer");
}

FMI2_Export fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      const fmi2Boolean value[]) {
    (void)vr;
    (void)value;
    return no_variables(c, nvr, "Boolean");
}

FMI2_Export fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                     const fmi2String value[]) {
    (void)vr;
    (void)value;
    return no_variables(c, nvr, "String");
}

/* ---- FMU state ------------------------------------------------------------- */

FMI2_Export fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate* FMUstate) {
    INSTANCE(c)
    if (*FMUstate == NULL) {
        *FMUstate = malloc(sizeof(Snapshot));
        if (*FMUstate == NULL) return fmi2Error;
    }
    memcpy(*FMUstate, &m->st, sizeof(Snapshot));
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    INSTANCE(c)
    if (FMUstate == NULL) return fmi2Error;
    memcpy(&m->st, FMUstate, sizeof(Snapshot));
    m->dx_valid = m->y_valid = 0;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate* FMUstate) {
    INSTANCE(c)
    if (FMUstate != NULL) {
        free(*FMUstate);
        *FMUstate = NULL;
    }
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t* size) {
    INSTANCE(c)
    (void)FMUstate;
    *size = sizeof(Snapshot);
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                             size_t size) {
    INSTANCE(c)
    if (FMUstate == NULL || size < sizeof(Snapshot)) return fmi2Error;
    memcpy(serializedState, FMUstate, sizeof(Snapshot));
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                               fmi2FMUstate* FMUstate) {
    INSTANCE(c)
    if (size != sizeof(Snapshot))
        return fail(m, "a serialized state of %lu bytes does not fit this FMU", (unsigned long)size);
    if (*FMUstate == NULL) {
        *FMUstate = malloc(sizeof(Snapshot));
        if (*FMUstate == NULL) return fmi2Error;
    }
    memcpy(*FMUstate, serializedState, sizeof(Snapshot));
    return fmi2OK;
}

/* ---- directional derivatives: forward mode of the CasADi expressions -------- */

FMI2_Export fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                                    size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                                    size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    INSTANCE(c)
    memset(m->seed, 0, sizeof m->seed);
    for (size_t k = 0; k < nKnown; k++) {
        fmi2ValueReference r = vKnown_ref[k];
        if (r < VR_DX) m->seed[r - VR_X] += dvKnown[k];
        else if (r >= VR_U && r < VR_P) m->seed[NX + r - VR_U] += dvKnown[k];
        else if (r >= VR_P && r < VR_Y) m->seed[NX + NU + r - VR_P] += dvKnown[k];
        else return fail(m, "%s is not a state, input or parameter (known of a directional derivative)",
                         r < VR_END ? VAR_NAME(r) : "unknown value reference");
    }
    m->arg[0] = m->st.x;
    m->arg[1] = m->st.u;
    m->arg[2] = m->st.p;
    m->arg[3] = m->seed;
    m->arg[4] = m->seed + NX;
    m->arg[5] = m->seed + NX + NU;
    m->res[0] = m->sens;
    if (MODEL_FWD(m->arg, m->res, m->iw, m->w, 0)) return fmi2Error;
    for (size_t k = 0; k < nUnknown; k++) {
        fmi2ValueReference r = vUnknown_ref[k];
        if (r < VR_DX) dvUnknown[k] = m->seed[r - VR_X];
        else if (r < VR_U) dvUnknown[k] = m->sens[r - VR_DX];
        else if (r >= VR_Y && r < VR_K) dvUnknown[k] = m->sens[NX + r - VR_Y];
        else return fail(m, "%s is not a derivative, output or state (unknown of a directional derivative)",
                         r < VR_END ? VAR_NAME(r) : "unknown value reference");
    }
    return fmi2OK;
}

/* ---- Model Exchange ----------------------------------------------------------- */

FMI2_Export fmi2Status fmi2EnterEventMode(fmi2Component c) {
    INSTANCE(c)
    m->st.mode = MODE_EVENT;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo* info) {
    INSTANCE(c)
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = fmi2False;
    info->nextEventTimeDefined = fmi2False;
    info->nextEventTime = 0.0;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    INSTANCE(c)
    m->st.mode = MODE_CONTINUOUS;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                                   fmi2Boolean* enterEventMode, fmi2Boolean* terminateSimulation) {
    INSTANCE(c)
    (void)noSetFMUStatePriorToCurrentPoint;
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    INSTANCE(c)
    m->st.time = time; /* the model is time-invariant: nothing to invalidate */
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    INSTANCE(c)
    if (nx != NX) return fail(m, "%lu continuous states given, the FMU has %d", (unsigned long)nx, NX);
    memcpy(m->st.x, x, sizeof(double) * NX);
    m->dx_valid = m->y_valid = 0;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    INSTANCE(c)
    if (nx != NX) return fail(m, "%lu derivatives requested, the FMU has %d", (unsigned long)nx, NX);
    if (ensure_dx(m)) return fmi2Error;
    memcpy(derivatives, m->dx, sizeof(double) * NX);
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    INSTANCE(c)
    (void)eventIndicators;
    return ni == 0 ? fmi2OK : fmi2Error;
}

FMI2_Export fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    INSTANCE(c)
    if (nx != NX) return fail(m, "%lu continuous states requested, the FMU has %d", (unsigned long)nx, NX);
    memcpy(x, m->st.x, sizeof(double) * NX);
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    INSTANCE(c)
    if (nx != NX) return fail(m, "%lu nominals requested, the FMU has %d", (unsigned long)nx, NX);
    memcpy(x_nominal, X_NOMINAL, sizeof(double) * NX);
    return fmi2OK;
}

/* ---- Co-Simulation ----------------------------------------------------------- */

FMI2_Export fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                                   const fmi2Integer order[], const fmi2Real value[]) {
    INSTANCE(c)
    (void)vr;
    (void)order;
    (void)value;
    return fail(m, "input derivatives of %lu inputs: not supported (canInterpolateInputs = false)", (unsigned long)nvr);
}

FMI2_Export fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                                    const fmi2Integer order[], fmi2Real value[]) {
    INSTANCE(c)
    (void)vr;
    (void)order;
    (void)value;
    return fail(m, "output derivatives of %lu outputs: not supported (maxOutputDerivativeOrder = 0)", (unsigned long)nvr);
}

FMI2_Export fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                                  fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    INSTANCE(c)
    (void)noSetFMUStatePriorToCurrentPoint;
#if HAS_CS
    if (communicationStepSize < 0.0) return fail(m, "communication step %g s < 0", communicationStepSize);
    if (cs_integrate(&m->solver, m, cs_rhs, cs_jac, m->st.x, X_NOMINAL, currentCommunicationPoint,
                     communicationStepSize, m->st.s[0], m->st.s[1], m->st.s[2], &m->st.h_next)) {
        m->dx_valid = m->y_valid = 0;
        return fail(m, "Rodas3: %s (communication step %g s)", m->solver.message, communicationStepSize);
    }
    m->st.time = currentCommunicationPoint + communicationStepSize;
    m->dx_valid = m->y_valid = 0;
    return fmi2OK;
#else
    (void)currentCommunicationPoint;
    return fail(m, "this FMU has no Co-Simulation interface (step %g s)", communicationStepSize);
#endif
}

FMI2_Export fmi2Status fmi2CancelStep(fmi2Component c) {
    INSTANCE(c)
    return fail(m, "nothing to cancel: fmi2DoStep never returns fmi2Pending");
}

FMI2_Export fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status* value) {
    INSTANCE(c)
    (void)s;
    *value = fmi2OK;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real* value) {
    INSTANCE(c)
    if (s != fmi2LastSuccessfulTime) return fmi2Discard;
    *value = m->st.time;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer* value) {
    INSTANCE(c)
    (void)s;
    (void)value;
    return fmi2Discard;
}

FMI2_Export fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean* value) {
    INSTANCE(c)
    if (s != fmi2Terminated) return fmi2Discard;
    *value = fmi2False;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String* value) {
    INSTANCE(c)
    (void)s;
    (void)value;
    return fmi2Discard;
}
