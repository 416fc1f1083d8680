/* A table with step events, for the compiled control loop's tests (written for ratetable's tests).
 *
 *   dphi/dt = w,   dw/dt = v_cmd - w + 0.5 y
 *
 * y counts step events: after a completed integrator step with phi >= 0.02 (y + 1) the FMU asks for
 * event mode (fmi3CompletedIntegratorStep's enterEventMode), where y := y + 1; so the events move
 * the motion (a period that mishandled one would show in phi and w from there on).
 * vr 0 time, 1 phi (output, state), 2 der(phi), 3 w (output, state), 4 der(w), 5 y (output, discrete),
 *    6 v_cmd (input). */
#include "me_model.h"

#define MODEL_TOKEN "{3d2c1b0a-9f8e-4d7c-a6b5-c4d3e2f1a0b9}"
#define MODEL_NX 2
#define MODEL_NV 7
#define MODEL_NVR 7
#define MODEL_EVENTS
#define MODEL_STEP_EVENTS

static const VarInfo VARS[MODEL_NVR] = {
    {K_TIME, T_F64, 0, 1}, {K_STATE, T_F64, 1, 1}, {K_DER, T_F64, 2, 1}, {K_STATE, T_F64, 3, 1},
    {K_DER, T_F64, 4, 1},  {K_LOCAL, T_F64, 5, 1}, {K_INPUT, T_F64, 6, 1},
};
static const double START[MODEL_NV] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
static const int STATE_VR[MODEL_NX] = {1, 3};
static const int DER_VR[MODEL_NX] = {2, 4};

static void model_eval(double *v, double t) {
    (void)t;
    v[2] = v[3];
    v[4] = v[6] - v[3] + 0.5 * v[5];
}

static int model_step_event(const double *v, double t) {
    (void)t;
    return v[1] >= 0.02 * (v[5] + 1.0);
}

static void model_event(double *v, double t, int *states_changed, int *next_defined, double *next_time) {
    (void)t;
    *states_changed = 0;
    *next_defined = 0;
    *next_time = 0.0;
    if (v[1] >= 0.02 * (v[5] + 1.0)) v[5] += 1.0;
}

#ifdef FMI2
#include "me2_runtime.c"
#else
#include "me_runtime.c"
#endif
