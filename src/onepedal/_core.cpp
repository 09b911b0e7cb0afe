// Python bindings of the C core (nanobind). Bindings only, no maths: every
// number is computed by core/. Structs are filled from dicts keyed by the C
// field names: the plant's from the X-macros in the headers, the loop's stages
// and the run config from their field tables (op_stage.h) read at run time, so
// a stage added to the registry needs nothing here (docs/extending.md).
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>
#include <nanobind/stl/tuple.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

extern "C" {
#include "onepedal/op_bound.h"
#include "onepedal/op_sim.h"
#include "onepedal/op_lanes.h"
#include "onepedal/op_tanh.h"
#include "op_fmu.h"
}

namespace nb = nanobind;
using Arr = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

namespace {

double get_num(const nb::dict &d, const char *key, const char *what) {
    if (!d.contains(key)) {
        throw nb::key_error((std::string(what) + ": missing key '" + key + "'").c_str());
    }
    return nb::cast<double>(d[key]);
}

// An integer field: the value must be a whole number in the int32 range (no silent truncation).
int32_t get_int(const nb::dict &d, const char *key, const char *what) {
    const double v = get_num(d, key, what);
    if (!std::isfinite(v) || v != std::floor(v) || v < -2147483648.0 || v > 2147483647.0)
        throw nb::value_error((std::string(what) + ": '" + key + "' must be an integer, got " +
                               std::to_string(v)).c_str());
    return (int32_t)v;
}

void check_keys(const nb::dict &d, const std::vector<std::string> &allowed, const char *what) {
    for (auto item : d) {
        std::string k = nb::cast<std::string>(item.first);
        bool ok = false;
        for (const auto &a : allowed) ok = ok || (a == k);
        if (!ok) throw nb::key_error((std::string(what) + ": unknown key '" + k + "'").c_str());
    }
}

std::vector<std::string> vehicle_fields() {
    return {
#define X(name, unit) #name,
        OP_VEHICLE_FIELDS(X)
#undef X
    };
}
std::vector<std::string> powertrain_fields() {
    return {
#define X(name, unit) #name,
        OP_POWERTRAIN_FIELDS(X)
#undef X
    };
}
op_vehicle_params to_vehicle(const nb::dict &d) {
    check_keys(d, vehicle_fields(), "vehicle");
    op_vehicle_params p;
#define X(name, unit) p.name = get_num(d, #name, "vehicle");
    OP_VEHICLE_FIELDS(X)
#undef X
    return p;
}
op_powertrain_params to_powertrain(const nb::dict &d) {
    check_keys(d, powertrain_fields(), "powertrain");
    op_powertrain_params p;
#define X(name, unit) p.name = get_num(d, #name, "powertrain");
    OP_POWERTRAIN_FIELDS(X)
#undef X
    return p;
}
std::string range_text(const op_field &f) {
    auto num = [](double v) {
        char b[32];
        std::snprintf(b, sizeof b, "%g", v);
        return std::string(b);
    };
    std::string t = std::string((f.open & OP_OPEN_LO) ? "(" : "[") + num(f.lo) + ", " + num(f.hi) +
                    ((f.open & OP_OPEN_HI) ? ")" : "]");
    if (f.type == OP_FIELD_INT) t += std::string(" (a whole number") + (f.choices[0] ? std::string(": ") + f.choices : "") + ")";
    return t;
}

// Fill a struct described by a field table from a dict: every field required,
// unknown keys and out-of-range values refused (the message names the key).
void fill_fields(void *params, const op_field *fields, int32_t n, const nb::dict &d, const std::string &what,
                 const char *skip = nullptr) {
    for (auto item : d) {
        const std::string k = nb::cast<std::string>(item.first);
        if (skip && k == skip) continue;
        bool ok = false;
        for (int32_t i = 0; i < n && !ok; ++i) ok = k == fields[i].name;
        if (!ok) {
            std::string allowed;
            for (int32_t i = 0; i < n; ++i) allowed += (i ? ", " : "") + std::string(fields[i].name);
            throw nb::key_error((what + ": unknown key '" + k + "' (allowed: " + (n ? allowed : "none") + ")").c_str());
        }
    }
    for (int32_t i = 0; i < n; ++i) {
        const op_field &f = fields[i];
        const double v = get_num(d, f.name, what.c_str());
        if (!op_field_ok(&f, v))
            throw nb::value_error((what + ": '" + f.name + "' = " + std::to_string(v) + " is outside the allowed range " +
                                   range_text(f)).c_str());
        op_field_set(&f, params, v);
    }
}


// The loop from {"sensor": {"kind": "ideal"}, ..., "controller": {"kind": "fcts", "mode": 0, ...}}.
void to_loop(op_loop &L, const nb::dict &d) {
    op_loop_init(&L);
    for (auto item : d) {
        const std::string k = nb::cast<std::string>(item.first);
        bool ok = false;
        for (int r = 0; r < OP_N_ROLES; ++r) ok = ok || k == op_role_name(r);
        if (!ok) {
            std::string roles;
            for (int r = 0; r < OP_N_ROLES; ++r) roles += (r ? ", " : "") + std::string(op_role_name(r));
            throw nb::key_error(("loop: unknown role '" + k + "' (" + roles + ")").c_str());
        }
    }
    for (int r = 0; r < OP_N_ROLES; ++r) {
        const std::string role = op_role_name(r);
        if (!d.contains(role.c_str())) throw nb::key_error(("loop: missing role '" + role + "'").c_str());
        nb::dict sd = nb::cast<nb::dict>(d[role.c_str()]);
        if (!sd.contains("kind")) throw nb::key_error(("loop." + role + ": missing key 'kind'").c_str());
        const std::string kind = nb::cast<std::string>(sd["kind"]);
        if (op_loop_set_stage(&L, r, kind.c_str()) != OP_OK) {
            std::string names;
            for (int32_t i = 0; i < op_stage_count(); ++i)
                if (op_stage_at(i)->role == r) names += (names.empty() ? "" : ", ") + std::string(op_stage_at(i)->name);
            throw nb::value_error(("loop." + role + ": unknown " + role + " '" + kind + "' (registered: " + names + ")").c_str());
        }
        const op_stage *st = L.stage[r];
        fill_fields(&L.params[r], st->fields, st->n_fields, sd, "loop." + role + " (" + kind + ")", "kind");
    }
    {
        int32_t role = -1;
        const char *why = 0;
        if (op_loop_check_why(&L, &role, &why) != OP_OK)
            throw nb::value_error((std::string("loop: the ") + (role >= 0 ? op_role_name(role) : "loop") +
                                   " stage refuses its parameters: " + (why ? why : "a stage is missing"))
                                      .c_str());
    }
}

nb::dict field_dict(const op_field &f) {
    nb::dict d;
    d["name"] = f.name; d["key"] = f.key; d["unit"] = f.unit;
    d["type"] = f.type == OP_FIELD_INT ? "int" : "real";
    d["lo"] = f.lo; d["hi"] = f.hi;
    d["lo_open"] = (f.open & OP_OPEN_LO) != 0; d["hi_open"] = (f.open & OP_OPEN_HI) != 0;
    nb::list ch;
    std::string c = f.choices;
    size_t a = 0;
    while (!c.empty() && a <= c.size()) {
        size_t b = c.find(',', a);
        if (b == std::string::npos) b = c.size();
        ch.append(c.substr(a, b - a));
        a = b + 1;
    }
    d["choices"] = ch;
    d["desc"] = f.desc;
    d["default"] = f.def;
    d["source"] = f.source;
    d["when"] = f.when;
    return d;
}

// What one stage gives and needs with these params: {"caps": [names], "needs": [names], "why": sentence or None}.
nb::dict stage_caps(const std::string &role, const std::string &kind, const nb::dict &params) {
    int32_t r = -1;
    for (int32_t i = 0; i < OP_N_ROLES; ++i) if (role == op_role_name(i)) r = i;
    const op_stage *st = r >= 0 ? op_stage_find(r, kind.c_str()) : nullptr;
    if (!st) throw nb::value_error(("stage_caps: unknown " + role + " '" + kind + "'").c_str());
    op_stage_params buf;
    std::memset(&buf, 0, sizeof buf);
    fill_fields(&buf, st->fields, st->n_fields, params, role + " (" + kind + ")", "kind");
    const char *why = nullptr;
    const int32_t caps = st->caps ? st->caps(&buf) : 0, needs = st->needs ? st->needs(&buf, &why) : 0;
    nb::list c, n;
    for (int32_t i = 0; i < OP_N_CAPS; ++i) {
        if (caps & (1 << i)) c.append(op_cap_name(i));
        if (needs & (1 << i)) n.append(op_cap_name(i));
    }
    nb::dict d;
    d["caps"] = c; d["needs"] = n;
    d["why"] = needs && why ? nb::object(nb::str(why)) : nb::none();
    return d;
}

// A stage's own cross-field check (op_stage.check) with these params: None, or its sentence naming the key.
nb::object stage_check(const std::string &role, const std::string &kind, const nb::dict &params) {
    int32_t r = -1;
    for (int32_t i = 0; i < OP_N_ROLES; ++i) if (role == op_role_name(i)) r = i;
    const op_stage *st = r >= 0 ? op_stage_find(r, kind.c_str()) : nullptr;
    if (!st) throw nb::value_error(("stage_check: unknown " + role + " '" + kind + "'").c_str());
    op_stage_params buf;
    std::memset(&buf, 0, sizeof buf);
    fill_fields(&buf, st->fields, st->n_fields, params, role + " (" + kind + ")", "kind");
    const char *why = nullptr;
    if (!st->check || st->check(&buf, &why) == OP_OK) return nb::none();
    return nb::str(why ? why : (role + ": the stage refuses its parameters").c_str());
}

// The registry, for the Python layer, docs and tests.
nb::list stages() {
    nb::list out;
    for (int32_t i = 0; i < op_stage_count(); ++i) {
        const op_stage *st = op_stage_at(i);
        nb::dict d;
        d["name"] = st->name;
        d["role"] = op_role_name(st->role);
        d["summary"] = st->summary;
        d["has_check"] = st->check != nullptr;
        nb::list fl;
        for (int32_t j = 0; j < st->n_fields; ++j) fl.append(field_dict(st->fields[j]));
        d["fields"] = fl;
        out.append(d);
    }
    return out;
}

// The rows of the friction capacity (op_control.h), for the Python layer to tell them in a law's table.
nb::list capacity_fields() {
    struct Probe { op_ctrl_capacity cap; };
#define OP_PARAMS_TYPE Probe
    static const op_field f[] = {OP_CTRL_CAPACITY_FIELDS(OP_STAGE_CAP_FIELD)};
#undef OP_PARAMS_TYPE
    nb::list out;
    for (const op_field &x : f) out.append(field_dict(x));
    return out;
}

nb::list config_fields() {
    int32_t n = 0;
    const op_field *f = op_sim_config_fields(&n);
    nb::list out;
    for (int32_t i = 0; i < n; ++i) out.append(field_dict(f[i]));
    return out;
}

op_env to_env(const nb::dict &d) {
    op_env e;
    e.grade_rad = get_num(d, "grade_rad", "env");
    e.v_wind_mps = get_num(d, "v_wind_mps", "env");
    e.aero_factor = get_num(d, "aero_factor", "env");
    e.mu_scale = get_num(d, "mu_scale", "env");
    e.T_brake_f_Nm = d.contains("T_brake_f_Nm") ? get_num(d, "T_brake_f_Nm", "env") : 0.0;
    e.T_brake_r_Nm = d.contains("T_brake_r_Nm") ? get_num(d, "T_brake_r_Nm", "env") : 0.0;
    e.T_req2_Nm = d.contains("T_req2_Nm") ? get_num(d, "T_req2_Nm", "env") : 0.0;
    e.kappa_1pm = d.contains("kappa_1pm") ? get_num(d, "kappa_1pm", "env") : 0.0;
    op_env_update(&e);
    return e;
}

nb::dict plant_out_dict(const op_plant_out &o) {
    nb::dict d;
    d["a_mps2"] = o.a_mps2; d["Fx_f_N"] = o.Fx_f_N; d["Fx_r_N"] = o.Fx_r_N;
    d["Fz_f_N"] = o.Fz_f_N; d["Fz_r_N"] = o.Fz_r_N; d["mu_f"] = o.mu_f; d["mu_r"] = o.mu_r;
    d["slip_f"] = o.slip_f; d["slip_r"] = o.slip_r; d["Fa_N"] = o.Fa_N;
    d["Froll_f_Nm"] = o.Froll_f_Nm; d["Froll_r_Nm"] = o.Froll_r_Nm;
    d["Fbrk_f_Nm"] = o.Fbrk_f_Nm; d["Fbrk_r_Nm"] = o.Fbrk_r_Nm;
    d["Fy_f_N"] = o.Fy_f_N; d["Fy_r_N"] = o.Fy_r_N;
    return d;
}

nb::ndarray<nb::numpy, double> owned_array(std::vector<size_t> shape) {
    size_t n = 1;
    for (auto s : shape) n *= s;
    double *buf = new double[n > 0 ? n : 1];
    std::memset(buf, 0, sizeof(double) * (n > 0 ? n : 1));
    nb::capsule owner(buf, [](void *p) noexcept { delete[] (double *)p; });
    return nb::ndarray<nb::numpy, double>(buf, shape.size(), shape.data(), owner);
}

// Profile keys: the reference signal and four environment signals as knots
// (op_signal.h), plus constants. One list, checked against the dict.
const std::vector<std::string> &profile_keys() {
    static const std::vector<std::string> keys = {
        "ref_kind", "ref_s", "ref_y", "ref_x0_m", "ref_v0_mps",
        "grade_s", "grade_y", "grade_by", "wind_s", "wind_y", "wind_by",
        "aero_s", "aero_y", "aero_by", "mu_s", "mu_y", "mu_by", "grade_offset_rad", "pedal_s", "pedal_y", "pedal_by",
        "curv_s", "curv_y", "curv_by"};
    return keys;
}

struct RunArgs {
    op_vehicle_params vp;
    op_powertrain_params pt;
    op_loop loop;
    op_sim_config cfg;
    op_profiles pr;
    double x0[OP_NX];
    std::vector<nb::object> keep;  // keeps the knot arrays alive
};

op_signal get_signal(const nb::dict &d, const std::string &name, std::vector<nb::object> &keep) {
    const std::string ks = name + "_s", ky = name + "_y", kb = name + "_by";
    for (const auto &k : {ks, ky})
        if (!d.contains(k.c_str()) || d[k.c_str()].is_none())
            throw nb::key_error(("profiles: missing '" + k + "'").c_str());
    Arr s = nb::cast<Arr>(d[ks.c_str()]);
    Arr y = nb::cast<Arr>(d[ky.c_str()]);
    if (s.shape(0) != y.shape(0) || s.shape(0) < 1)
        throw nb::value_error(("profiles: " + ks + " and " + ky + " must have the same non-zero length").c_str());
    if (s.shape(0) > (size_t)INT32_MAX) throw nb::value_error(("profiles: " + ks + " is too long").c_str());
    keep.push_back(nb::borrow(d[ks.c_str()]));
    keep.push_back(nb::borrow(d[ky.c_str()]));
    op_signal sg;
    sg.s = s.data();
    sg.y = y.data();
    sg.n = (int32_t)s.shape(0);
    sg.by = d.contains(kb.c_str()) ? get_int(d, kb.c_str(), "profiles") : OP_BY_TIME;
    if (!op_signal_ok(&sg))
        throw nb::value_error(("profiles: signal '" + name + "' is not well formed (finite knots, non-decreasing, "
                               "at most two equal knots, by = 0 time or 1 position)").c_str());
    return sg;
}

void fill_profiles(op_profiles &pr, const nb::dict &profiles, std::vector<nb::object> &keep) {
    check_keys(profiles, profile_keys(), "profiles");
    std::memset(&pr, 0, sizeof pr);
    pr.ref.kind = get_int(profiles, "ref_kind", "profiles");
    pr.ref.sig = get_signal(profiles, "ref", keep);
    pr.ref.x0_m = get_num(profiles, "ref_x0_m", "profiles");
    pr.ref.v0_mps = get_num(profiles, "ref_v0_mps", "profiles");
    if (!op_reference_ok(&pr.ref))
        throw nb::value_error("profiles: the reference is not well formed (ref_kind 0 acceleration, 1 speed, "
                              "2 position; a time signal; finite ref_x0_m, ref_v0_mps)");
    pr.grade_rad = get_signal(profiles, "grade", keep);
    pr.wind_mps = get_signal(profiles, "wind", keep);
    pr.aero_factor = get_signal(profiles, "aero", keep);
    pr.mu_scale = get_signal(profiles, "mu", keep);
    pr.grade_offset_rad = get_num(profiles, "grade_offset_rad", "profiles");
    if (profiles.contains("pedal_s")) pr.pedal = get_signal(profiles, "pedal", keep); /* optional: n = 0 */
    if (profiles.contains("curv_s")) pr.curvature_1pm = get_signal(profiles, "curv", keep); /* n = 0: straight */
}

void fill_config(op_sim_config &cfg, const nb::dict &config) {
    int32_t n = 0;
    const op_field *f = op_sim_config_fields(&n);
    std::memset(&cfg, 0, sizeof cfg);
    fill_fields(&cfg, f, n, config, "config");
}

void fill_run(RunArgs &a, const nb::dict &vehicle, const nb::dict &powertrain,
              const nb::dict &loop, const nb::dict &config, const nb::dict &profiles,
              Arr x0) {
    a.vp = to_vehicle(vehicle);
    a.pt = to_powertrain(powertrain);
    to_loop(a.loop, loop);
    fill_config(a.cfg, config);
    fill_profiles(a.pr, profiles, a.keep);
    if (x0.shape(0) != OP_NX) throw nb::value_error("x0 must have 8 entries [x, v, omega_f, omega_r, T, dT, T2, dT2]");
    for (int i = 0; i < OP_NX; ++i) a.x0[i] = x0.data()[i];
}

// The time signals on the tick grid, as the runner evaluates them (for plots and tests).
nb::ndarray<nb::numpy, double> sample_profiles(nb::dict config, nb::dict profiles) {
    op_sim_config cfg;
    op_profiles pr;
    std::vector<nb::object> keep;
    fill_config(cfg, config);
    fill_profiles(pr, profiles, keep);
    auto out = owned_array({(size_t)cfg.n_steps + 1, (size_t)OP_N_SAMPLED});
    if (op_profiles_sample(&cfg, &pr, out.data()) != OP_OK) throw nb::value_error("sample_profiles: bad input");
    return out;
}

// A controller written in Python (onepedal.PythonController): a stage outside the registry whose params
// hold the object; its step calls obj.step(dict) with the GIL. The slower path, for prototyping: one
// Python call per tick (docs/extending.md measures it). The first exception stops the run (NaN torque ->
// status nonfinite) and is raised after it.
struct PyCtl {
    PyObject *obj;
    std::string *error;  // the first exception's text, raised after the run
    // the friction limit (controller.friction_limit) and what it needs, the rows every model-based law shares
    op_ctrl_model model;
    int32_t friction_limit;
    op_ctrl_capacity cap;
};
struct PyCtlState {
    op_grade_cache grade;
    op_ctrl_capacity_state cap;
};

static void py_reset_(const void *pv, void *sv) {
    const PyCtl *c = (const PyCtl *)pv;
    PyCtlState *s = (PyCtlState *)sv;
    op_grade_cache_reset(&s->grade);
    op_ctrl_capacity_reset(&c->cap, &s->cap);
}

// The friction-limit rows of a Python controller, copied by name from a compiled law that has them (the
// PID's params: its model, friction limit and capacity rows are the scenario's).
static void py_fill_limit(PyCtl &c, const op_stage *st, const void *params) {
#define CP(type, name, key, unit, lo, hi, open, choices, def, source, when, desc) \
    { const op_field *f = op_stage_field(st, #name); if (f) c.model.name = (OP_CTYPE_##type)op_field_get(f, params); }
    OP_CTRL_MODEL_FIELDS(CP)
#undef CP
#define CP(type, name, key, unit, lo, hi, open, choices, def, source, when, desc) \
    { const op_field *f = op_stage_field(st, #name); if (f) c.cap.name = (OP_CTYPE_##type)op_field_get(f, params); }
    OP_CTRL_CAPACITY_FIELDS(CP)
#undef CP
    const op_field *f = op_stage_field(st, "friction_limit");
    c.friction_limit = f ? (int32_t)op_field_get(f, params) : 0;
}

static void py_step_(const void *pv, void *sv, const op_ctrl_input *in, op_ctrl_output *out) {
    const PyCtl *c = (const PyCtl *)pv;
    PyCtlState *st = (PyCtlState *)sv;
    op_grade_cache_update(&st->grade, in->k.grade_rad);
    out->T_req_Nm = NAN;
    out->Fxf_cmd_N = out->Fmax_N = out->F_N = out->gain_N = NAN;
    out->error = NAN;
    out->saturated = 0;
    if (!c->error->empty()) return;
    nb::gil_scoped_acquire gil;
    try {
        nb::dict d;
#define K(name, unit, desc) d[#name] = in->k.name;
        OP_VEHICLE_SIGNALS(K)
#undef K
        d["x_ref_m"] = in->x_ref_m; d["v_ref_mps"] = in->v_ref_mps; d["a_ref_mps2"] = in->a_ref_mps2;
        d["T_applied_Nm"] = in->T_applied_Nm; d["dt_s"] = in->dt_s; d["demand"] = (bool)in->demand;
        d["T_dem_Nm"] = in->T_dem_Nm; d["brake_rear"] = (bool)in->brake_rear;
        nb::object r = nb::borrow(c->obj).attr("step")(d);
        nb::dict o = nb::cast<nb::dict>(r);
        auto num = [&](const char *k, double dflt) { return o.contains(k) ? nb::cast<double>(o[k]) : dflt; };
        if (!o.contains("T_req_Nm")) throw std::runtime_error("step() must return a dict with 'T_req_Nm'");
        out->T_req_Nm = num("T_req_Nm", NAN);
        out->Fxf_cmd_N = num("Fxf_cmd_N", NAN); out->Fmax_N = num("Fmax_N", NAN); out->F_N = num("F_N", NAN);
        out->gain_N = num("gain_N", NAN); out->error = num("error", NAN);
        out->saturated = o.contains("saturated") ? (nb::cast<bool>(o["saturated"]) ? 1 : 0) : 0;
        out->T_rear_Nm = num("T_rear_Nm", 0.0);
        out->Fmax_r_N = num("Fmax_r_N", NAN);
        if (!(out->T_rear_Nm <= 0.0)) throw std::runtime_error("step(): 'T_rear_Nm' must be <= 0 (a braking torque)");
        // the friction limit: the law's torque held within the capacity FCTS uses (op_ctrl_limit)
        op_ctrl_limit(&c->model, c->friction_limit, &c->cap, &st->cap, &st->grade, in, out);
    } catch (nb::python_error &e) {
        *c->error = e.what();
        out->T_req_Nm = NAN;
    } catch (std::exception &e) {
        *c->error = e.what();
        out->T_req_Nm = NAN;
    }
}

static const op_stage k_py_stage = {"python", OP_ROLE_CONTROLLER, "a controller written in Python (not in the registry)",
                                    0, 0, sizeof(PyCtl), sizeof(PyCtlState), 0, py_reset_, 0, 0, py_step_, 0, 0, 0,
                                    [](const void *p, const char **why) {
                                        return op_ctrl_capacity_needs(&((const PyCtl *)p)->cap, why);
                                    }};

nb::dict run(nb::dict vehicle, nb::dict powertrain, nb::dict loop, nb::dict config,
             nb::dict profiles, Arr x0, nb::object py_controller) {
    RunArgs a;
    fill_run(a, vehicle, powertrain, loop, config, profiles, x0);
    const int32_t rows = op_sim_trace_rows(&a.cfg);
    auto trace = owned_array({(size_t)rows, (size_t)OP_N_TRACE});
    op_sim_result res;
    std::string py_error;
    if (!py_controller.is_none()) {
        static_assert(sizeof(PyCtl) <= sizeof(op_stage_params), "the loop's params hold the Python controller");
        static_assert(sizeof(PyCtlState) <= sizeof(op_loop_states::controller), "the loop's state holds it");
        PyCtl c{};
        c.obj = py_controller.ptr();
        c.error = &py_error;
        py_fill_limit(c, a.loop.stage[OP_ROLE_CONTROLLER], &a.loop.params[OP_ROLE_CONTROLLER]);
        a.loop.stage[OP_ROLE_CONTROLLER] = &k_py_stage;
        std::memset(&a.loop.params[OP_ROLE_CONTROLLER], 0, sizeof a.loop.params[OP_ROLE_CONTROLLER]);
        std::memcpy(&a.loop.params[OP_ROLE_CONTROLLER], &c, sizeof c);
        py_controller.attr("reset")();
    }
    {
        nb::gil_scoped_release release;  // the core is reentrant: threads may run in parallel
        op_sim_run(&a.vp, &a.pt, &a.loop, &a.cfg, &a.pr, a.x0, rows > 0 ? trace.data() : nullptr, rows, &res);
    }
    if (!py_error.empty()) throw std::runtime_error("the Python controller raised: " + py_error);
    nb::dict out;
    out["status"] = res.status;
    out["k_end"] = res.k_end;
    out["t_end_s"] = res.t_end_s;
    out["n_trace_rows"] = res.n_trace_rows;
    auto m = owned_array({(size_t)OP_N_METRICS});
    std::memcpy(m.data(), res.metrics, sizeof(double) * OP_N_METRICS);
    out["metrics"] = m;
    out["trace"] = trace;
    return out;
}

using Mat = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;

// Columns of a batch's loop matrix: (role, field) of every stage of the loop, in role then table order.
std::vector<std::tuple<std::string, std::string>> loop_columns(nb::dict loop) {
    op_loop L;
    op_loop_init(&L);
    std::vector<std::tuple<std::string, std::string>> v;
    for (int r = 0; r < OP_N_ROLES; ++r) {
        if (!loop.contains(op_role_name(r))) throw nb::key_error((std::string("loop: missing role '") + op_role_name(r) + "'").c_str());
        nb::dict sd = nb::cast<nb::dict>(loop[op_role_name(r)]);
        const std::string kind = nb::cast<std::string>(sd["kind"]);
        const op_stage *st = op_stage_find(r, kind.c_str());
        if (!st) throw nb::value_error(("loop." + std::string(op_role_name(r)) + ": unknown kind '" + kind + "'").c_str());
        for (int32_t j = 0; j < st->n_fields; ++j) v.emplace_back(op_role_name(r), st->fields[j].name);
    }
    return v;
}

//: Per-run columns of a batch besides the parameter structs.
const std::vector<std::string> &batch_run_columns() {
    static const std::vector<std::string> c = {"grade_offset_rad", "ref_x0_m", "ref_v0_mps", "mu_usable",
                                               "mu_margin_road"};
    return c;
}

// Run a chunk of runs that share the profiles and the stage kinds; parameters vary
// per row. Vehicle/powertrain columns follow their X-macros, loop columns follow
// loop_columns(loop), run columns batch_run_columns(). Every row is range-checked
// like a single run. The GIL is released: Python threads run chunks in parallel
// (the core is reentrant, no globals).
nb::dict run_batch(Mat vehicle, Mat powertrain, nb::dict loop, Mat loop_values, nb::dict config, nb::dict profiles,
                   Mat x0, Mat runs, bool simd) {
    const size_t n = vehicle.shape(0);
    const size_t nv = vehicle_fields().size(), np_ = powertrain_fields().size();
    const size_t nl = loop_columns(loop).size(), nr = batch_run_columns().size();
    if (vehicle.shape(1) != nv || powertrain.shape(0) != n || powertrain.shape(1) != np_ ||
        loop_values.shape(0) != n || loop_values.shape(1) != nl || x0.shape(0) != n || x0.shape(1) != OP_NX ||
        runs.shape(0) != n || runs.shape(1) != nr)
        throw nb::value_error("run_batch: parameter matrices must be (N, fields) with the same N");
    RunArgs a;
    nb::dict v0, p0;  // placeholders: each row sets every vehicle and powertrain field
    for (const auto &k : vehicle_fields()) v0[k.c_str()] = 0.0;
    for (const auto &k : powertrain_fields()) p0[k.c_str()] = 0.0;
    double x00[OP_NX] = {0, 0, 0, 0, 0, 0};
    size_t shape1[1] = {OP_NX};
    fill_run(a, v0, p0, loop, config, profiles, Arr(x00, 1, shape1));
    a.cfg.trace_every = 0;
    // every loop value in its field's range (the core would refuse the run; say which)
    std::vector<const op_field *> lf;
    std::vector<int> lrole;
    for (int r = 0; r < OP_N_ROLES; ++r)
        for (int32_t j = 0; j < a.loop.stage[r]->n_fields; ++j) {
            lf.push_back(&a.loop.stage[r]->fields[j]);
            lrole.push_back(r);
        }
    for (size_t i = 0; i < n; ++i)
        for (size_t c = 0; c < nl; ++c)
            if (!op_field_ok(lf[c], loop_values.data()[i * nl + c]))
                throw nb::value_error(("run_batch: run " + std::to_string(i) + ": loop." + op_role_name(lrole[c]) + " '" +
                                       lf[c]->name + "' = " + std::to_string(loop_values.data()[i * nl + c]) +
                                       " is outside the allowed range " + range_text(*lf[c])).c_str());
    auto metrics = owned_array({n, (size_t)OP_N_METRICS});
    auto status = owned_array({n});
    auto t_end = owned_array({n});
    {
        nb::gil_scoped_release release;
        // the runs in groups of OP_LANES, ticked together (op_lanes.h: each run's numbers are op_sim_run's)
        std::vector<op_sim> sims(OP_LANES);
        std::vector<op_loop> loops(OP_LANES, a.loop);
        op_vehicle_params vp[OP_LANES];
        op_powertrain_params pt[OP_LANES];
        op_sim_config cfg[OP_LANES];
        op_profiles pr[OP_LANES];
        op_loop *lp[OP_LANES];
        op_sim_result res[OP_LANES];
        const int32_t lanes_simd = simd && op_lanes_simd() ? 1 : 0;
        for (size_t g = 0; g < n; g += OP_LANES) {
            const size_t w = n - g < (size_t)OP_LANES ? n - g : (size_t)OP_LANES;
            for (size_t l = 0; l < w; ++l) {
                const size_t i = g + l;
                const double *rv = vehicle.data() + i * nv, *rp = powertrain.data() + i * np_,
                             *rl = loop_values.data() + i * nl, *rr = runs.data() + i * nr;
                size_t j = 0;
#define X(name, unit) vp[l].name = rv[j++];
                OP_VEHICLE_FIELDS(X)
#undef X
                j = 0;
#define X(name, unit) pt[l].name = rp[j++];
                OP_POWERTRAIN_FIELDS(X)
#undef X
                loops[l] = a.loop;
                for (size_t c = 0; c < nl; ++c) op_field_set(lf[c], &loops[l].params[lrole[c]], rl[c]);
                lp[l] = &loops[l];
                cfg[l] = a.cfg;
                pr[l] = a.pr;
                pr[l].grade_offset_rad = rr[0];
                pr[l].ref.x0_m = rr[1];      // integration constants of the run's reference
                pr[l].ref.v0_mps = rr[2];
                cfg[l].mu_usable = rr[3];
                cfg[l].mu_margin_road = rr[4];
            }
            op_sim_run_lanes((int32_t)w, sims.data(), vp, pt, lp, cfg, pr, x0.data() + g * OP_NX, res, lanes_simd);
            for (size_t l = 0; l < w; ++l) {
                std::memcpy(metrics.data() + (g + l) * OP_N_METRICS, res[l].metrics, sizeof(double) * OP_N_METRICS);
                status.data()[g + l] = res[l].status;
                t_end.data()[g + l] = res[l].t_end_s;
            }
        }
    }
    nb::dict out;
    out["metrics"] = metrics;
    out["status"] = status;
    out["t_end_s"] = t_end;
    return out;
}

// Per-tick environments of an analysis (grade, wind, aero factor arrays of length n).
std::vector<op_env> env_list(Arr grade, Arr wind, Arr aero, size_t n) {
    if (grade.shape(0) != n || wind.shape(0) != n || aero.shape(0) != n)
        throw nb::value_error("grade, wind and aero must have one entry per tick");
    std::vector<op_env> env(n);
    for (size_t k = 0; k < n; ++k) {
        env[k].grade_rad = grade.data()[k];
        env[k].v_wind_mps = wind.data()[k];
        env[k].aero_factor = aero.data()[k];
        env[k].mu_scale = 1.0;
        env[k].T_brake_f_Nm = 0.0;
        env[k].T_brake_r_Nm = 0.0;
        env[k].T_req2_Nm = 0.0;
        env[k].kappa_1pm = 0.0;
        op_env_update(&env[k]);
    }
    return env;
}

// Traction limits (op_traction_limits) at each (v, environment, mu); a loop, no maths.
nb::dict traction_limits(nb::dict vehicle, Arr v, Arr grade, Arr wind, Arr aero, Arr mu, int layout) {
    const op_vehicle_params vp = to_vehicle(vehicle);
    const size_t n = v.shape(0);
    if (mu.shape(0) != n) throw nb::value_error("mu must have one entry per speed");
    std::vector<op_env> env = env_list(grade, wind, aero, n);
    auto amax = owned_array({n}), amin = owned_array({n}), dmax = owned_array({n}), dmin = owned_array({n});
    auto fzmax = owned_array({n}), fzmin = owned_array({n});
    for (size_t k = 0; k < n; ++k) {
        op_traction t;
        op_traction_limits(&vp, layout, &env[k], v.data()[k], mu.data()[k], &t);
        amax.data()[k] = t.a_max_mps2; amin.data()[k] = t.a_min_mps2;
        dmax.data()[k] = t.da_max_dv; dmin.data()[k] = t.da_min_dv;
        fzmax.data()[k] = t.Fz_f_max_N; fzmin.data()[k] = t.Fz_f_min_N;
    }
    nb::dict out;
    out["a_max"] = amax; out["a_min"] = amin; out["da_max_dv"] = dmax; out["da_min_dv"] = dmin;
    out["Fz_f_at_max"] = fzmax; out["Fz_f_at_min"] = fzmin;
    return out;
}

double speed_error_bound(nb::dict vehicle, Arr v_ref, Arr grade, Arr wind, Arr aero, Arr mu, double h_s,
                         int k0, double v0, double tol, int layout) {
    const op_vehicle_params vp = to_vehicle(vehicle);
    const size_t n = v_ref.shape(0);
    if (mu.shape(0) != n) throw nb::value_error("mu must have one entry per tick");
    if (n < 1 || k0 < 0 || (size_t)k0 >= n || !(h_s > 0.0) || !(tol > 0.0))
        throw nb::value_error("speed_error_bound: need n >= 1, 0 <= k0 < n, h > 0, tol > 0");
    std::vector<op_env> env = env_list(grade, wind, aero, n);
    double out;
    {
        nb::gil_scoped_release release;
        out = op_speed_error_bound(&vp, layout, env.data(), mu.data(), v_ref.data(), (int32_t)n, k0, h_s, v0, tol);
    }
    return out;
}

// Speeds reachable at each tick k0..n-1 from v0 at k0 (op_speed_reach without a tube); NaN before k0.
nb::tuple speed_reach(nb::dict vehicle, Arr grade, Arr wind, Arr aero, Arr mu, double h_s, int k0, double v0,
                      int layout) {
    const op_vehicle_params vp = to_vehicle(vehicle);
    const size_t n = mu.shape(0);
    if (n < 1 || k0 < 0 || (size_t)k0 >= n || !(h_s > 0.0))
        throw nb::value_error("speed_reach: need n >= 1, 0 <= k0 < n, h > 0");
    std::vector<op_env> env = env_list(grade, wind, aero, n);
    auto lo = owned_array({n}), hi = owned_array({n});
    for (size_t k = 0; k < (size_t)k0; ++k) lo.data()[k] = hi.data()[k] = NAN;
    op_speed_reach(&vp, layout, env.data(), mu.data(), nullptr, (int32_t)n, k0, h_s, v0, 0.0, lo.data(), hi.data());
    return nb::make_tuple(lo, hi);
}

std::vector<std::tuple<std::string, std::string, std::string>> trace_columns() {
    std::vector<std::tuple<std::string, std::string, std::string>> v;
    for (int32_t i = 0; i < OP_N_TRACE; ++i) v.emplace_back(op_trace_name(i), op_trace_unit(i), op_trace_desc(i));
    return v;
}
std::vector<std::tuple<std::string, std::string, std::string>> metric_list() {
    std::vector<std::tuple<std::string, std::string, std::string>> v;
    for (int32_t i = 0; i < OP_N_METRICS; ++i) v.emplace_back(op_metric_name(i), op_metric_unit(i), op_metric_desc(i));
    return v;
}

}  // namespace

NB_MODULE(_core, m) {
    m.doc() = "onepedal C core bindings (bulk run; per-step functions are for tests and debugging)";
    m.def("run", &run, nb::arg("vehicle"), nb::arg("powertrain"), nb::arg("loop"),
          nb::arg("config"), nb::arg("profiles"), nb::arg("x0"), nb::arg("py_controller") = nb::none(),
          "Run one closed-loop simulation in C; returns status, metrics and the trace array.");
    m.def("run_batch", &run_batch, nb::arg("vehicle"), nb::arg("powertrain"), nb::arg("loop"), nb::arg("loop_values"),
          nb::arg("config"), nb::arg("profiles"), nb::arg("x0"), nb::arg("runs"), nb::arg("simd") = true,
          "Run N simulations that share profiles and stage kinds, in groups of lanes (op_lanes.h; simd = False: the "
          "scalar step in every lane, the same numbers); returns metrics (N, M), status and t_end.");
    m.def("lanes_simd", []() { return op_lanes_simd() != 0; },
          "True where the batch's vector kernel (AVX2) runs on this CPU.");
    m.attr("LANES") = OP_LANES;
    m.def("loop_columns", &loop_columns, nb::arg("loop"), "(role, field) of the loop matrix of run_batch.");
    m.attr("MU_TOL") = OP_MU_TOL;
    m.def("capacity_fields", &capacity_fields, "The friction capacity's rows (op_control.h) as field dicts.");
    m.def("batch_run_columns", &batch_run_columns, "Per-run columns of run_batch's `runs` matrix.");
    m.def("roles", []() {
        nb::list out;
        for (int32_t r = 0; r < OP_N_ROLES; ++r) out.append(op_role_name(r));
        return out;
    }, "The roles' names in the core's role numbers (op_role_name).");
    m.def("stage_caps", &stage_caps, nb::arg("role"), nb::arg("kind"), nb::arg("params"),
          "What a stage gives the loop (op_stage.caps) and needs of it (op_stage.needs) with these params.");
    m.def("stage_check", &stage_check, nb::arg("role"), nb::arg("kind"), nb::arg("params"),
          "A stage's cross-field check (op_stage.check): None or the sentence that names the key.");
    m.def("cap_names", []() {
        nb::list out;
        for (int32_t i = 0; i < OP_N_CAPS; ++i) out.append(op_cap_name(i));
        return out;
    }, "The capability bits' names (op_cap_name), bit i at index i.");
    m.def("cap_descs", []() {
        nb::list out;
        for (int32_t i = 0; i < OP_N_CAPS; ++i) out.append(op_cap_desc(i));
        return out;
    }, "What each capability bit is (op_cap_desc), bit i at index i.");
    m.def("stages", &stages, "The registry: name, role, summary and field table of every stage kind.");
    m.def("config_fields", &config_fields, "Field table of the run configuration (op_sim_config).");
    m.def("sample_profiles", &sample_profiles, nb::arg("config"), nb::arg("profiles"),
          "The time signals on the tick grid (n_steps+1, 7): x_ref, v_ref, a_ref, grade, wind, aero, mu_scale.");
    m.def("profile_keys", &profile_keys);
    // the one-pedal map's curve (op_driver.h), from the stage's field dict, for tests and plots
    auto pedal_params = [](const nb::dict &d) {
        op_pedal_map_params p;
        std::memset(&p, 0, sizeof p);
        fill_fields(&p, op_pedal_map_stage.fields, op_pedal_map_stage.n_fields, d, "pedal-map", "kind");
        if (op_pedal_map_stage.check(&p, 0) != OP_OK) throw nb::value_error("pedal-map: the bands do not fit in [0, 1]");
        return p;
    };
    m.def("pedal_coast_point", [pedal_params](const nb::dict &d, double v) {
        const op_pedal_map_params p = pedal_params(d);
        return op_pedal_coast_point(&p, v);
    }, nb::arg("params"), nb::arg("v_mps"), "Coast point p0(v) of the pedal map.");
    m.def("pedal_map_torque", [pedal_params](const nb::dict &d, double pedal, double v) {
        const op_pedal_map_params p = pedal_params(d);
        return op_pedal_map_torque(&p, pedal, v);
    }, nb::arg("params"), nb::arg("pedal"), nb::arg("v_mps"), "The map's demand without its memory [N m].");
    m.def("pedal_regen_fade", [pedal_params](const nb::dict &d, double T, double vw) {
        const op_pedal_map_params p = pedal_params(d);
        return op_pedal_regen_fade(&p, T, vw);
    }, nb::arg("params"), nb::arg("T_Nm"), nb::arg("v_wheel_mps"), "A regen demand faded with the rotor's speed.");
    m.def("tanh", [](double x) { return op_tanh(x); }, nb::arg("x"),
          "The laws' tanh (op_tanh.h): the C stages' number on every platform.");
    m.def("tire_peak_slip", [](double B, double C) {
        op_tire_params p{B, C, 1.0};
        return op_tire_peak_slip(&p);
    });
    m.def("traction_limits", &traction_limits, nb::arg("vehicle"), nb::arg("v"), nb::arg("grade"), nb::arg("wind"),
          nb::arg("aero"), nb::arg("mu"), nb::arg("layout") = 0,
          "Largest/smallest body accelerations at each speed (op_traction_limits; layout 0 fwd, 1 rwd, 2 awd).");
    m.def("speed_error_bound", &speed_error_bound, nb::arg("vehicle"), nb::arg("v_ref"), nb::arg("grade"),
          nb::arg("wind"), nb::arg("aero"), nb::arg("mu"), nb::arg("h"), nb::arg("k0"), nb::arg("v0"), nb::arg("tol"),
          nb::arg("layout") = 0, "Smallest worst-case speed error any controller can reach from v0 at tick k0 (op_speed_error_bound).");
    m.def("speed_reach", &speed_reach, nb::arg("vehicle"), nb::arg("grade"), nb::arg("wind"), nb::arg("aero"),
          nb::arg("mu"), nb::arg("h"), nb::arg("k0"), nb::arg("v0"), nb::arg("layout") = 0,
          "Interval of speeds reachable at each tick from v0 at tick k0 (op_speed_reach, no tube).");
    m.def("fmu_variables", [](int kind) {
        // the FMU's inputs and outputs, from the tables of core/fmu/op_fmu.h (modelDescription.xml's source)
        nb::list outs, ins;
        for (int32_t i = 0; i < op_fmu_n_outputs(kind); ++i)
            outs.append(nb::make_tuple(std::string(op_fmu_output_name(kind, i)), std::string(op_fmu_output_unit(kind, i)),
                                       std::string(op_fmu_output_desc(kind, i))));
        for (int32_t i = 0; i < op_fmu_n_inputs(kind); ++i)
            ins.append(nb::make_tuple(std::string(op_fmu_input_name(kind, i)), std::string(op_fmu_input_unit(kind, i)),
                                      op_fmu_input_start(kind, i), std::string(op_fmu_input_desc(kind, i))));
        nb::dict d;
        d["outputs"] = outs;
        d["inputs"] = ins;
        return d;
    }, nb::arg("kind"), "Inputs (name, unit, start, desc) and outputs (name, unit, desc) of an FMU kind (op_fmu.h).");
    m.def("trace_columns", &trace_columns);
    m.def("metric_list", &metric_list);
    m.def("vehicle_fields", &vehicle_fields);
    m.def("powertrain_fields", &powertrain_fields);
    m.attr("NX") = OP_NX;
    m.attr("SENSOR_MAX_DELAY_TICKS") = OP_SENSOR_MAX_DELAY - 1;

    // ---- per-step functions (debugging and tests only) ----
    m.def("tire_mu", [](double B, double C, double D, double scale, double slip) {
        op_tire_params p{B, C, D};
        double d = 0.0;
        double mu = op_tire_mu(&p, scale, slip, &d);
        return std::make_tuple(mu, d);
    });
    m.def("tire_slip", [](double v_rw, double v, double eps) {
        double a = 0.0, b = 0.0;
        double s = op_tire_slip(v_rw, v, eps, &a, &b);
        return std::make_tuple(s, a, b);
    });
    m.def("plant_deriv", [](nb::dict vehicle, nb::dict powertrain, nb::dict env, Arr y, double T_req) {
        op_plant_model pm;
        op_vehicle_params vp = to_vehicle(vehicle);
        op_powertrain_params pt = to_powertrain(powertrain);
        op_plant_init(&pm, &vp, &pt, 0.0);
        op_env e = to_env(env);
        if (y.shape(0) != OP_NX) throw nb::value_error("y must have 8 entries [x, v, omega_f, omega_r, T, dT, T2, dT2]");
        auto dy = owned_array({(size_t)OP_NX});
        auto jac = owned_array({3, 3});
        op_plant_out o;
        op_plant_deriv(&pm, &e, y.data(), T_req, dy.data(), &o, jac.data());
        return std::make_tuple(dy, plant_out_dict(o), jac);
    });
    m.def("plant_step", [](nb::dict vehicle, nb::dict powertrain, nb::dict env, Arr y, double T_req,
                           double h, int substeps, double tol) {
        op_plant_model pm;
        op_vehicle_params vp = to_vehicle(vehicle);
        op_powertrain_params pt = to_powertrain(powertrain);
        if (substeps < 1) throw nb::value_error("substeps must be >= 1");
        op_plant_init(&pm, &vp, &pt, h / substeps);
        op_env e = to_env(env);
        if (y.shape(0) != OP_NX) throw nb::value_error("y must have 8 entries [x, v, omega_f, omega_r, T, dT, T2, dT2]");
        if (substeps < 1) throw nb::value_error("substeps must be >= 1");
        auto out = owned_array({(size_t)OP_NX});
        std::memcpy(out.data(), y.data(), sizeof(double) * OP_NX);
        op_plant_step(&pm, &e, T_req, h, substeps, tol, out.data(), nullptr, nullptr);
        return out;
    });
    m.def("torque_limit", [](nb::dict actuator, double T, double w) {
        op_loop L;
        op_loop_init(&L);
        if (op_loop_set_stage(&L, OP_ROLE_ACTUATOR, "torque-limit") != OP_OK) throw nb::value_error("no torque-limit stage");
        fill_fields(&L.params[OP_ROLE_ACTUATOR], L.stage[OP_ROLE_ACTUATOR]->fields, L.stage[OP_ROLE_ACTUATOR]->n_fields,
                    actuator, "actuator", "kind");
        return op_torque_limit(&L.params[OP_ROLE_ACTUATOR].op_torque_limit, T, w);
    });
    // One controller tick of any registered controller: {"kind": ..., fields} and the input.
    // Required input keys: the knowledge the paper's laws read and the reference; the
    // other knowledge channels, T_applied_Nm and dt_s may be given (default NaN, 0, 0.01).
    m.def("ctrl_step", [](nb::dict controller, nb::dict inp) {
        op_loop L;
        op_loop_init(&L);
        if (!controller.contains("kind")) throw nb::key_error("controller: missing key 'kind'");
        const std::string kind = nb::cast<std::string>(controller["kind"]);
        if (op_loop_set_stage(&L, OP_ROLE_CONTROLLER, kind.c_str()) != OP_OK)
            throw nb::value_error(("controller: unknown kind '" + kind + "'").c_str());
        const op_stage *st = L.stage[OP_ROLE_CONTROLLER];
        fill_fields(&L.params[OP_ROLE_CONTROLLER], st->fields, st->n_fields, controller, "controller", "kind");
        op_ctrl_input in;
        std::memset(&in, 0, sizeof in);
        const char *required[] = {"x_m", "v_mps", "omega_f_radps", "a_mps2", "grade_rad", "Fa_N", "Fx_r_N", "Fz_f_N",
                                  "x_ref_m", "v_ref_mps", "a_ref_mps2"};
        const char *optional[] = {"omega_r_radps", "T_hub_Nm", "mu_peak", "mu_hat", "mu_conf", "T_applied_Nm", "dt_s",
                                  "T_dem_Nm"};
        for (auto item : inp) {
            const std::string k = nb::cast<std::string>(item.first);
            bool ok = false;
            for (auto q : required) ok = ok || k == q;
            for (auto q : optional) ok = ok || k == q;
            if (!ok) throw nb::key_error(("input: unknown key '" + k + "'").c_str());
        }
        auto opt = [&](const char *k, double dflt) { return inp.contains(k) ? get_num(inp, k, "input") : dflt; };
        for (auto q : required) (void)get_num(inp, q, "input");  // the required keys are there
        // every knowledge channel: given, or NaN (a law must not read what it was not given)
#define K(name, unit, desc) in.k.name = opt(#name, NAN);
        OP_VEHICLE_SIGNALS(K)
#undef K
        in.x_ref_m = get_num(inp, "x_ref_m", "input");
        in.v_ref_mps = get_num(inp, "v_ref_mps", "input");
        in.a_ref_mps2 = get_num(inp, "a_ref_mps2", "input");
        in.T_applied_Nm = opt("T_applied_Nm", 0.0);
        in.dt_s = opt("dt_s", 0.01);
        in.demand = inp.contains("T_dem_Nm") ? 1 : 0; // a driver's demand: the controller arbitrates it
        in.T_dem_Nm = opt("T_dem_Nm", NAN);
        op_ctrl_output o;
        op_loop_reset(&L);
        st->controller(&L.params[OP_ROLE_CONTROLLER], op_loop_state(&L, OP_ROLE_CONTROLLER), &in, &o);
        nb::dict d;
        d["T_req_Nm"] = o.T_req_Nm; d["Fxf_cmd_N"] = o.Fxf_cmd_N; d["Fmax_N"] = o.Fmax_N;
        d["F_N"] = o.F_N; d["gain_N"] = o.gain_N; d["error"] = o.error; d["saturated"] = o.saturated;
        return d;
    });
}
