/* Registry of stage kinds and the loop object (op_loop.h). Read-only tables only. */
#include "onepedal/op_loop.h"

#include <math.h>
#include <string.h>

#define OP_STAGE_PTR(prefix) &prefix##_stage,
static const op_stage *const k_stages[] = {OP_STAGE_LIST(OP_STAGE_PTR)};
#undef OP_STAGE_PTR

static const char *const k_roles[OP_N_ROLES] = {"sensor", "estimator", "controller", "actuator", "driver"};

int32_t op_stage_count(void) { return OP_COUNT(k_stages); }

const op_stage *op_stage_at(int32_t i) { return (i >= 0 && i < OP_COUNT(k_stages)) ? k_stages[i] : 0; }

const char *op_role_name(int32_t role) { return (role >= 0 && role < OP_N_ROLES) ? k_roles[role] : 0; }

static const char *const k_caps[OP_N_CAPS] = {"brake_rear", "demand", "mu_hat", "state", "drive_rear", "drive_both"};

static const char *const k_cap_descs[OP_N_CAPS] = {
    "friction brakes on the free axle", "torque demand or hold request", "friction estimate",
    "estimate of speed, grade, forces and loads", "motor on the rear axle", "motor on each axle"};

const char *op_cap_name(int32_t i) { return (i >= 0 && i < OP_N_CAPS) ? k_caps[i] : 0; }

const char *op_cap_desc(int32_t i) { return (i >= 0 && i < OP_N_CAPS) ? k_cap_descs[i] : 0; }

const op_stage *op_stage_find(int32_t role, const char *name)
{
    int32_t i;
    if (!name) return 0;
    for (i = 0; i < OP_COUNT(k_stages); ++i) {
        if (k_stages[i]->role == role && strcmp(k_stages[i]->name, name) == 0) return k_stages[i];
    }
    return 0;
}

const op_field *op_stage_field(const op_stage *st, const char *name)
{
    int32_t i;
    if (!st || !name) return 0;
    for (i = 0; i < st->n_fields; ++i) {
        if (strcmp(st->fields[i].name, name) == 0) return &st->fields[i];
    }
    return 0;
}

int32_t op_field_ok(const op_field *f, op_real v)
{
    if (!isfinite(v)) return 0;
    if (f->type == OP_FIELD_INT && (v != floor(v) || fabs(v) > 2147483647.0)) return 0;
    if ((f->open & OP_OPEN_LO) ? !(v > f->lo) : !(v >= f->lo)) return 0;
    if ((f->open & OP_OPEN_HI) ? !(v < f->hi) : !(v <= f->hi)) return 0;
    return 1;
}

void op_field_set(const op_field *f, void *params, op_real v)
{
    unsigned char *at = (unsigned char *)params + f->offset;
    if (f->type == OP_FIELD_INT) {
        const int32_t i = (int32_t)v;
        memcpy(at, &i, sizeof i);
    } else {
        memcpy(at, &v, sizeof v);
    }
}

op_real op_field_get(const op_field *f, const void *params)
{
    const unsigned char *at = (const unsigned char *)params + f->offset;
    if (f->type == OP_FIELD_INT) {
        int32_t i;
        memcpy(&i, at, sizeof i);
        return (op_real)i;
    } else {
        op_real v;
        memcpy(&v, at, sizeof v);
        return v;
    }
}

void op_loop_init(op_loop *L) { memset(L, 0, sizeof *L); }

void *op_loop_state(op_loop *L, int32_t role)
{
    switch (role) {
    case OP_ROLE_SENSOR: return &L->states.sensor;
    case OP_ROLE_ESTIMATOR: return &L->states.estimator;
    case OP_ROLE_CONTROLLER: return &L->states.controller;
    case OP_ROLE_ACTUATOR: return &L->states.actuator;
    case OP_ROLE_DRIVER: return &L->states.driver;
    default: return 0;
    }
}

size_t op_loop_state_capacity(int32_t role)
{
    op_loop_states *z = 0;
    switch (role) {
    case OP_ROLE_SENSOR: return sizeof z->sensor;
    case OP_ROLE_ESTIMATOR: return sizeof z->estimator;
    case OP_ROLE_CONTROLLER: return sizeof z->controller;
    case OP_ROLE_ACTUATOR: return sizeof z->actuator;
    case OP_ROLE_DRIVER: return sizeof z->driver;
    default: return 0;
    }
}

int32_t op_loop_set_stage(op_loop *L, int32_t role, const char *name)
{
    const op_stage *st = op_stage_find(role, name);
    if (!st) return OP_ERR_BAD_INPUT;
    L->stage[role] = st;
    memset(&L->params[role], 0, sizeof L->params[role]);
    memset(op_loop_state(L, role), 0, op_loop_state_capacity(role));
    return OP_OK;
}

int32_t op_loop_set(op_loop *L, int32_t role, const char *field, op_real v)
{
    const op_field *f;
    if (role < 0 || role >= OP_N_ROLES || !L->stage[role]) return OP_ERR_BAD_INPUT;
    f = op_stage_field(L->stage[role], field);
    if (!f || !op_field_ok(f, v)) return OP_ERR_BAD_INPUT;
    op_field_set(f, &L->params[role], v);
    return OP_OK;
}

/* What each stage needs (op_stage.needs) another stage of the loop gives (op_stage.caps). */
static int32_t check_needs(const op_loop *L, int32_t *role, const char **why)
{
    int32_t r, have = 0;
    for (r = 0; r < OP_N_ROLES; ++r)
        if (L->stage[r]->caps) have |= L->stage[r]->caps(&L->params[r]);
    for (r = 0; r < OP_N_ROLES; ++r) {
        const char *w = 0;
        const int32_t need = L->stage[r]->needs ? L->stage[r]->needs(&L->params[r], &w) : 0;
        if (need & ~have) {
            if (role) *role = r;
            if (why) *why = w;
            return OP_ERR_BAD_INPUT;
        }
    }
    if (role) *role = -1;
    return OP_OK;
}

int32_t op_loop_check_why(const op_loop *L, int32_t *role, const char **why)
{
    int32_t r, i;
    const char *w = 0;
    if (role) *role = -1;
    if (why) *why = 0;
    for (r = 0; r < OP_N_ROLES; ++r) {
        const op_stage *st = L->stage[r];
        if (role) *role = r;
        if (!st || st->role != r || !st->reset) return OP_ERR_BAD_INPUT;
        if ((r == OP_ROLE_SENSOR && !st->sensor) || (r == OP_ROLE_ESTIMATOR && !st->estimator) ||
            (r == OP_ROLE_CONTROLLER && !st->controller) || (r == OP_ROLE_ACTUATOR && !st->actuator) ||
            (r == OP_ROLE_DRIVER && !st->driver))
            return OP_ERR_BAD_INPUT;
        if (st->params_size > sizeof L->params[r] || st->state_size > op_loop_state_capacity(r)) return OP_ERR_BAD_INPUT;
        for (i = 0; i < st->n_fields; ++i) {
            if (!op_field_ok(&st->fields[i], op_field_get(&st->fields[i], &L->params[r]))) {
                if (why) *why = st->fields[i].key; /* the key: its range is in the field table */
                return OP_ERR_BAD_INPUT;
            }
        }
        if (st->check && st->check(&L->params[r], &w) != OP_OK) {
            if (why) *why = w;
            return OP_ERR_BAD_INPUT;
        }
    }
    return check_needs(L, role, why);
}

int32_t op_loop_check(const op_loop *L) { return op_loop_check_why(L, 0, 0); }

int32_t op_loop_driven_rear(const op_loop *L)
{
    const op_stage *act = L->stage[OP_ROLE_ACTUATOR];
    return act && act->caps && (act->caps(&L->params[OP_ROLE_ACTUATOR]) & OP_CAP_DRIVE_REAR) != 0;
}

int32_t op_loop_drive_both(const op_loop *L)
{
    const op_stage *act = L->stage[OP_ROLE_ACTUATOR];
    return act && act->caps && (act->caps(&L->params[OP_ROLE_ACTUATOR]) & OP_CAP_DRIVE_BOTH) != 0;
}

void op_loop_reset(op_loop *L)
{
    int32_t r;
    for (r = 0; r < OP_N_ROLES; ++r) {
        if (L->stage[r]) L->stage[r]->reset(&L->params[r], op_loop_state(L, r));
    }
}

void op_loop_tick(op_loop *L, const op_truth *truth, op_real T_motor_Nm, op_real T_motor2_Nm, op_driver_input *di,
                  op_real T_applied_Nm, op_tick_io *io)
{
    op_ctrl_input *in = &io->in;
    op_ctrl_output *c = &io->c;
    op_act_input *ai = &io->ai;
    L->stage[OP_ROLE_SENSOR]->sensor(&L->params[OP_ROLE_SENSOR], op_loop_state(L, OP_ROLE_SENSOR), truth, &io->meas);
    L->stage[OP_ROLE_ESTIMATOR]->estimator(&L->params[OP_ROLE_ESTIMATOR], op_loop_state(L, OP_ROLE_ESTIMATOR), &io->meas,
                                           &in->k);
    /* the driver: the reference passed on, or a demand (a one-pedal map reads the pedal profile) */
    di->k = in->k;
    io->dr.hold = 0;
    L->stage[OP_ROLE_DRIVER]->driver(&L->params[OP_ROLE_DRIVER], op_loop_state(L, OP_ROLE_DRIVER), di, &io->dr);
    in->x_ref_m = io->dr.x_ref_m;
    in->v_ref_mps = io->dr.v_ref_mps;
    in->a_ref_mps2 = io->dr.a_ref_mps2;
    in->demand = io->dr.demand;
    in->T_dem_Nm = io->dr.T_dem_Nm;
    in->T_applied_Nm = T_applied_Nm;
    in->dt_s = di->dt_s;
    {
        const op_stage *act = L->stage[OP_ROLE_ACTUATOR];
        const int32_t caps = act->caps ? act->caps(&L->params[OP_ROLE_ACTUATOR]) : 0;
        in->brake_rear = (caps & OP_CAP_BRAKE_REAR) != 0;
        in->driven_rear = (caps & OP_CAP_DRIVE_REAR) != 0; /* op_loop_driven_rear */
        in->drive_both = (caps & OP_CAP_DRIVE_BOTH) != 0;
    }
    /* a law for the driven axle only; with a motor on each axle NaN: the actuator shares the request */
    c->T_rear_Nm = in->drive_both ? NAN : 0.0;
    c->Fmax_r_N = NAN;
    L->stage[OP_ROLE_CONTROLLER]->controller(&L->params[OP_ROLE_CONTROLLER], op_loop_state(L, OP_ROLE_CONTROLLER), in, c);
    ai->T_req_Nm = c->T_req_Nm;
    ai->omega_f_radps = truth->omega_f_radps;
    ai->T_hub_Nm = T_motor_Nm;
    ai->dt_s = di->dt_s;
    ai->omega_r_radps = truth->omega_r_radps;
    ai->T_rear_Nm = c->T_rear_Nm;
    ai->Fmax_f_N = c->Fmax_N;
    ai->Fmax_r_N = c->Fmax_r_N;
    ai->hold = io->dr.hold;
    ai->T_hub2_Nm = T_motor2_Nm;
    io->ao.T_brake_f_Nm = io->ao.T_brake_r_Nm = 0.0; /* an actuator without brakes */
    io->ao.T2_Nm = 0.0;                              /* and with one motor */
    L->stage[OP_ROLE_ACTUATOR]->actuator(&L->params[OP_ROLE_ACTUATOR], op_loop_state(L, OP_ROLE_ACTUATOR), ai, &io->ao);
}

void op_loop_restart_actuator(op_loop *L, op_tick_io *io, op_real T_motor_Nm, op_real T_motor2_Nm)
{
    const op_stage *act = L->stage[OP_ROLE_ACTUATOR];
    /* its limits at the start do not depend on the hub torque: the same request */
    if (act->reset) act->reset(&L->params[OP_ROLE_ACTUATOR], op_loop_state(L, OP_ROLE_ACTUATOR));
    io->ai.T_hub_Nm = T_motor_Nm;
    io->ai.T_hub2_Nm = T_motor2_Nm;
    io->ao.T_brake_f_Nm = io->ao.T_brake_r_Nm = 0.0;
    io->ao.T2_Nm = 0.0;
    act->actuator(&L->params[OP_ROLE_ACTUATOR], op_loop_state(L, OP_ROLE_ACTUATOR), &io->ai, &io->ao);
}

int32_t op_loop_limited(const op_tick_io *io, op_real mu_peak, op_real Fz_f_N)
{
    return (io->c.saturated ? 1 : 0) + (io->ao.clipped ? 2 : 0) +
           (fabs(io->c.Fxf_cmd_N) > mu_peak * (Fz_f_N > 0.0 ? Fz_f_N : 0.0) ? 4 : 0);
}
