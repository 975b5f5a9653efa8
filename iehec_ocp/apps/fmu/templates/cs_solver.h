/* The embedded solver of the Co-Simulation interface: Rodas3, a 4-stage
 * L-stable, stiffly accurate Rosenbrock method of order 3 with an embedded
 * order-2 error estimate (Sandu et al. 1997), on the exact Jacobian the model
 * code provides; adaptive steps under a relative tolerance with the absolute
 * tolerance rtol x nominal of each state, or fixed steps for real-time use.
 */
#ifndef IEHEC_CS_SOLVER_H
#define IEHEC_CS_SOLVER_H

#include "model_config.h"

/* Right-hand side xdot = f(x) and dense column-major Jacobian df/dx at the
 * inputs and parameters the context holds; 0 on success. */
typedef int (*cs_rhs_fn)(void* ctx, const double* x, double* xdot);
typedef int (*cs_jac_fn)(void* ctx, const double* x, double* jac);

typedef struct {
    double jac[IEHEC_ALLOC(NX * NX)];
    double lu[IEHEC_ALLOC(NX * NX)];
    int piv[IEHEC_ALLOC(NX)];
    double k[4][IEHEC_ALLOC(NX)];
    double f0[IEHEC_ALLOC(NX)];
    double ftmp[IEHEC_ALLOC(NX)];
    double ytmp[IEHEC_ALLOC(NX)];
    double ynew[IEHEC_ALLOC(NX)];
    double rhs[IEHEC_ALLOC(NX)];
    long steps, rejected, jacobians;
    char message[256];
} cs_solver;

/* Integrate x over [t, t + H] with the inputs held; rtol > 0; h_max = 0 means
 * no limit; h_fixed > 0 selects fixed steps (no error control); *h_next holds
 * the step to try first (0: choose) and returns the next proposal.
 * Returns 0 on success, else a message in s->message. */
int cs_integrate(cs_solver* s, void* ctx, cs_rhs_fn rhs, cs_jac_fn jac, double* x, const double* nominal,
                 double t, double H, double rtol, double h_max, double h_fixed, double* h_next);

#endif /* IEHEC_CS_SOLVER_H */
