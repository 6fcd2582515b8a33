/* The C kernel's data (ckernel.c): one struct of pointers into the numpy arrays that
 * ckernel.py allocates, and the entry points it calls through ctypes. */
#ifndef ISOLATOR_TMM_CKERNEL_H
#define ISOLATOR_TMM_CKERNEL_H
#include <stdint.h>

/* status codes, as kernel_data.py */
enum { OK = 0, NON_FINITE = 1, LEFT_WORKSPACE = 2, NOT_CONVERGED = 3 };
/* tmm_t.predictor, as kernel_data.py */
enum { NEWMARK = 0, EXTRAPOLATED = 1 };

/* ckernel.py's _Struct, field by field; shapes in its workspace() */
typedef struct {
    int64_t n, points, nh, nb, max_h, max_b;
    int64_t predictor;  /* NEWMARK or EXTRAPOLATED (kernel_data.py) */
    const int64_t *branch_hinges, *branch_bodies, *branch_body_count, *motor_hinges;
    const int64_t *hinge_actuator;
    const double *base_points, *hinge_frames, *hinge_stiffness, *hinge_damping;
    const double *body_mass, *body_inertia, *body_l_ic, *body_l_io;
    const double *platform_inertia, *platform_l_inputs, *platform_l_ic, *gravity;
    double platform_mass;
    /* work arrays */
    double *z;          /* (n, points, 12, 8) branch maps */
    double *y;          /* (nh, 6, 8) hinge (d, phi) maps */
    double *rc;         /* (nb, 3, 8) body centre maps */
    double *comp;       /* (nh, 6) */
    double *system;     /* (6n, 6n) */
    double *scaled;     /* (6n, 8 (6n / 8 + 1)): the scaled system and right-hand side, padded rows */
    double *rhs, *sol, *rows, *cols, *r_tmp, *c_tmp;   /* (6n,) */
    double *arms;       /* (n, 6) */
    double *states;     /* (3, n, points, 13): accepted, being computed, the step before */
    double *body_u, *hinge_u, *platform_u, *loads;     /* (2, nb, 6) (2, nh, 6) (2, 6) (2, n, 6) */
    double *body_b, *body_h, *hinge_b, *hinge_h, *platform_b, *platform_h;
    double *outputs;    /* (2n + 9,) */
    double *body_a, *hinge_a, *platform_a;  /* (nb, 6) (nh, 6) (6,) accelerations a step back */
    double *history;    /* (5,): steps of history held (0 or 1), their dt, passes run,
                         * steps in a row the extrapolation held, its failures on one pass */
    int64_t *scaled_steps;  /* (1,) steps since the last equilibration */
} tmm_t;

int tmm_run_steps(tmm_t *w, double *bodies, double *hinges, double *platform, double dt,
                  double beta, double gamma, int64_t iterations, int64_t n_steps,
                  const double *poses, const double *forces, int64_t n_forces,
                  const int64_t *sample, double *samples, double *sample_states,
                  double workspace_limit, int64_t *done);
int tmm_static(tmm_t *w, const double *pose, const double *forces, double tolerance,
               int64_t max_passes);
void tmm_pass(tmm_t *w, double a0, double a1, const double *pose, const double *forces);
#endif
