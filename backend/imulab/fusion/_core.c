/* The robust orientation filter's inner loop (imulab.fusion.robust is its Python face).
 *
 * Frames: S the sensor, I an almost-inertial frame (the gyroscope's strapdown integral), E6 the
 * frame whose z is up (I with its inclination corrected), E the world: ENU, y along magnetic
 * north (E6 turned about z by the heading offset delta). q_world_sensor = Rz(delta) q_acc q_gyr.
 * Units: gyr rad/s, acc m/s^2, mag any (only its direction, its norm relative to the learned
 * reference and its dip are used), dt s. Quaternions w, x, y, z; v_A = q_AB v_B q_AB*.
 *
 * Pieces, each a small function: the strapdown step; the low-pass of the acceleration in I
 * (a second-order Butterworth, so linear accelerations that average out over the filter's time
 * constant do not tilt the estimate), each sample weighted down while the sensor turns fast
 * (turn_weight: a servo turn's centripetal acceleration does not average out), and the
 * inclination correction; rest detection and the gyro bias estimated at rest; the field's
 * reference (norm and dip) learned from the data and the disturbance rejection, which always
 * ends (a new homogeneous field is taken after mag_new_time_s, any field after
 * mag_max_reject_s); the heading correction; the 1 sigma model. Nothing here restarts from a
 * single sample: the state is set once, at the first sample (the field's part once more, at
 * the first still sample's worth of gravity).
 */
#include <math.h>
#include <stddef.h>
#include <string.h>

#define N_PARAMS 27

/* a start's samples count as gravity within this of 1 g (0.2 g): a jolt or a tap beyond it
 * neither tilts the first seconds' mean nor starts the rest detector's low-pass */
#define START_ACC_TOL_MPS2 2.0

/* a quiet spell (turning slower than 0.55 acc_turn_rad_s) this long ends a fast turn's hold */
#define TURN_QUIET_S 0.25

typedef struct {
    double tau_acc_s;          /* the acceleration low-pass's time constant */
    double tau_mag_s;          /* the heading correction's time constant */
    double acc_reject_mps2;    /* | |a| - g | beyond this (a tap, an impact): kept out of the low-pass */
    double acc_turn_rad_s;     /* gravity's weight halves at this turn rate (0: off); see turn_weight */
    double acc_turn_max_s;     /* ... for this long at most: a longer fast turn takes gravity in again */
    double rest_gyr_rad_s;     /* rest: the rate's deviation from its low-pass below this ... */
    double rest_acc_mps2;      /* ... and the acceleration's below this ... */
    double rest_time_s;        /* ... for this long */
    double rest_lp_tau_s;      /* the rest detector's low-pass */
    double bias_tau_rest_s;    /* how fast the bias follows the mean rate at rest */
    double bias_tau_motion_s;  /* the horizontal bias from the inclination corrections in motion (0: off) */
    double bias_max_rad_s;     /* the bias estimate's bound */
    double mag_lp_tau_s;       /* the field norm's and dip's low-pass */
    double mag_norm_tol;       /* relative: the field's norm within this of the reference */
    double mag_dip_tol_rad;    /* the dip within this of the reference */
    double mag_ref_tau_s;      /* the reference follows an undisturbed field this slowly */
    double mag_new_time_s;     /* a steady new field (in motion) becomes the reference after this */
    double mag_new_min_gyr_rad_s; /* ... counting only while turning faster than this */
    double mag_max_reject_s;   /* the longest rejection: then the field is taken whatever it is */
    double mag_init_s;         /* the heading converges fast over the first seconds of a reference */
    double sig_floor_rad;      /* sigma: what no filter removes (the model, the truth's own) */
    double sig_bias0_rad_s;    /* sigma: the initial bias uncertainty */
    double sig_bias_walk;      /* sigma: the bias's random walk (rad/s/sqrt(s)) */
    double sig_acc_corr_s;     /* sigma: the correlation time of the linear acceleration */
    double sig_mag_dir_rad;    /* sigma: the field direction's noise */
    double sig_inc0_rad;       /* sigma: the first sample's inclination uncertainty */
    double sig_gyr_scale;      /* sigma: the gyroscope's scale error: fast turns add |w| dt times this */
} params_t;

typedef struct {
    int started, mag_started, ref_set, mag_valid;
    int gravity_set; /* the inclination has one still sample's worth of gravity */
    double q_gyr[4], q_acc[4], delta;
    double bias[3];
    /* the acceleration low-pass in I: second-order Butterworth, direct form II per axis */
    double lp_dt, lp_b[3], lp_a[2], lp_z[3][2], acc_lp[3];
    double acc_time, acc_n; /* the first tau_acc_s (turn-weighted): a mean in I (no start-up transient) */
    double turn_time, quiet_time; /* seconds turning fast since the last quiet spell; of this one */
    /* rest detection */
    double rest_gyr_lp[3], rest_acc_lp[3], rest_time;
    int rest, rest_lp_set; /* rest_lp_set: its acceleration low-pass started from a near-g sample */
    /* the field */
    double norm_lp, dip_lp, ref_norm, ref_dip, cand_norm, cand_dip, cand_time, reject_time;
    double mag_time; /* seconds since the reference was (re)set: the fast start */
    double ref_time; /* seconds of the first reference's learning (its mean, mag_init_s long) */
    /* sigma (rad; rad/s) */
    double sig_inc, sig_head, sig_bias, lin_dev2;
} state_t;

int imulab_fusion_n_params(void) { return N_PARAMS; }
void imulab_fusion_bias(const state_t *s, double out[3]) { memcpy(out, s->bias, sizeof(s->bias)); }
size_t imulab_fusion_state_size(void) { return sizeof(state_t); }

static void qmul(const double a[4], const double b[4], double out[4]) {
    double w = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3];
    double x = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2];
    double y = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1];
    double z = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0];
    out[0] = w; out[1] = x; out[2] = y; out[3] = z;
}

static void qnormalize(double q[4]) {
    double n = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    q[0] /= n; q[1] /= n; q[2] /= n; q[3] /= n;
}

/* v_A = q v_B q*, by the cross-product form */
static void qrotate(const double q[4], const double v[3], double out[3]) {
    double tx = 2 * (q[2] * v[2] - q[3] * v[1]);
    double ty = 2 * (q[3] * v[0] - q[1] * v[2]);
    double tz = 2 * (q[1] * v[1] - q[2] * v[0]);
    out[0] = v[0] + q[0] * tx + q[2] * tz - q[3] * ty;
    out[1] = v[1] + q[0] * ty + q[3] * tx - q[1] * tz;
    out[2] = v[2] + q[0] * tz + q[1] * ty - q[2] * tx;
}

static double norm3(const double v[3]) { return sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]); }

static double wrap_pi(double a) {
    while (a > M_PI) a -= 2 * M_PI;
    while (a < -M_PI) a += 2 * M_PI;
    return a;
}

static double gain(double dt, double tau) { return tau > 0 ? 1.0 - exp(-dt / tau) : 1.0; }

/* the second-order Butterworth low-pass at cut-off sqrt(2)/(2 pi tau), by the bilinear transform */
static void lp_coefficients(state_t *s, const params_t *p, double dt) {
    double fc = M_SQRT2 / (2 * M_PI * p->tau_acc_s);
    double c = tan(M_PI * fc * dt);
    double d = c * c + M_SQRT2 * c + 1;
    s->lp_b[0] = c * c / d; s->lp_b[1] = 2 * s->lp_b[0]; s->lp_b[2] = s->lp_b[0];
    s->lp_a[0] = 2 * (c * c - 1) / d; s->lp_a[1] = (1 - M_SQRT2 * c + c * c) / d;
    s->lp_dt = dt;
}

/* the filter's state for a steady input x (no transient at the start) */
static void lp_steady(state_t *s, const double x_in[3]) {
    double x[3] = {x_in[0], x_in[1], x_in[2]};
    for (int i = 0; i < 3; i++) {
        double y = x[i];
        s->lp_z[i][0] = y * (1 - s->lp_b[0]);
        s->lp_z[i][1] = y * (s->lp_b[2] - s->lp_a[1]);
        s->acc_lp[i] = y;
    }
}

static void lp_step(state_t *s, const double x[3]) {
    for (int i = 0; i < 3; i++) {
        double y = s->lp_b[0] * x[i] + s->lp_z[i][0];
        s->lp_z[i][0] = s->lp_b[1] * x[i] - s->lp_a[0] * y + s->lp_z[i][1];
        s->lp_z[i][1] = s->lp_b[2] * x[i] - s->lp_a[1] * y;
        s->acc_lp[i] = y;
    }
}

/* the rotation taking the unit vector a to +z, the shortest one (no turn about z) */
static void tilt_to_up(const double a[3], double out[4]) {
    if (a[2] > -0.999999) {
        double w = sqrt(0.5 * (1 + a[2]));
        out[0] = w; out[1] = 0.5 * a[1] / w; out[2] = -0.5 * a[0] / w; out[3] = 0;
    } else {
        out[0] = 0; out[1] = 1; out[2] = 0; out[3] = 0;
    }
}

/* How much a sample's acceleration says about gravity while the sensor turns at |w|: an IMU off
 * the axis of a turn feels its centripetal acceleration w^2 r, which points at the axis all
 * through the turn, so it does not average out in I over a turn of less than a revolution (on a
 * servo rig, every move). 1 / (1 + (|w| / w_c)^4): the centripetal tilt's square against a
 * tolerance's, 1 when still, 1/2 at w_c, ~0 in a fast turn, where the strapdown holds. */
static double turn_weight(state_t *s, const params_t *p, const double w[3], double dt) {
    if (!(p->acc_turn_rad_s > 0)) return 1.0;
    double r = norm3(w) / p->acc_turn_rad_s;
    double wt = 1.0 / (1.0 + r * r * r * r);
    /* A hold that always ends: turned for long (carried, shaken) the strapdown's scale error
     * would tilt the estimate more than the centripetal acceleration does, so once the fast
     * turns since the last quiet spell (a servo's pose) add up to acc_turn_max_s, gravity
     * comes in at full weight again until the next quiet spell. */
    if (wt < 0.5) s->turn_time += dt;
    s->quiet_time = wt > 0.9 ? s->quiet_time + dt : 0;
    if (s->quiet_time >= TURN_QUIET_S) s->turn_time = 0;
    return s->turn_time > p->acc_turn_max_s ? 1.0 : wt;
}

static void strapdown(state_t *s, const double w[3], double dt) {
    double angle = norm3(w) * dt;
    if (angle < 1e-12) return;
    double h = sin(0.5 * angle) / (norm3(w));
    double step[4] = {cos(0.5 * angle), w[0] * h, w[1] * h, w[2] * h};
    qmul(s->q_gyr, step, s->q_gyr);
    qnormalize(s->q_gyr);
}

static void rest_detect(state_t *s, const params_t *p, const double gyr[3], const double acc[3],
                        double dt) {
    double k = gain(dt, p->rest_lp_tau_s), dg = 0, da = 0;
    if (!s->rest_lp_set && fabs(norm3(acc) - 9.80665) <= START_ACC_TOL_MPS2) {
        /* started by a jolt: the low-pass starts again from the first sample near gravity */
        for (int i = 0; i < 3; i++) s->rest_acc_lp[i] = acc[i];
        s->rest_lp_set = 1;
    }
    for (int i = 0; i < 3; i++) {
        s->rest_gyr_lp[i] += k * (gyr[i] - s->rest_gyr_lp[i]);
        s->rest_acc_lp[i] += k * (acc[i] - s->rest_acc_lp[i]);
        dg += (gyr[i] - s->rest_gyr_lp[i]) * (gyr[i] - s->rest_gyr_lp[i]);
        da += (acc[i] - s->rest_acc_lp[i]) * (acc[i] - s->rest_acc_lp[i]);
    }
    int still = dg < p->rest_gyr_rad_s * p->rest_gyr_rad_s && da < p->rest_acc_mps2 * p->rest_acc_mps2
                && norm3(s->rest_gyr_lp) < p->bias_max_rad_s;
    s->rest_time = still ? s->rest_time + dt : 0;
    s->rest = s->rest_time >= p->rest_time_s;
}

static void bias_at_rest(state_t *s, const params_t *p, double dt) {
    double k = gain(dt, p->bias_tau_rest_s);
    double since = s->rest_time - p->rest_time_s; /* the mean over this rest, then a low-pass */
    if (dt / (since + dt) > k) k = dt / (since + dt);
    for (int i = 0; i < 3; i++) s->bias[i] += k * (s->rest_gyr_lp[i] - s->bias[i]);
    /* at rest the bias is known to the gyro's noise averaged over bias_tau_rest_s */
    s->sig_bias = s->sig_bias * (1 - k) + k * 0.1 * p->sig_bias0_rad_s;
}

static void clamp_bias(state_t *s, const params_t *p) {
    for (int i = 0; i < 3; i++) {
        if (s->bias[i] > p->bias_max_rad_s) s->bias[i] = p->bias_max_rad_s;
        if (s->bias[i] < -p->bias_max_rad_s) s->bias[i] = -p->bias_max_rad_s;
    }
}

/* the low-passed gravity in I, turned by q_acc: the correction that takes it to up. Returns 1
 * where this sample's acceleration entered the low-pass. */
static int inclination(state_t *s, const params_t *p, const double acc[3], double wt,
                       double dt) {
    double a_I[3], a_E[3], c[4];
    double g = norm3(acc);
    int used = fabs(g - 9.80665) <= p->acc_reject_mps2;
    qrotate(s->q_gyr, acc, a_I);
    if (used) {
        if (fabs(dt - s->lp_dt) > 1e-3 * s->lp_dt) lp_coefficients(s, p, dt);
        if (s->acc_time < p->tau_acc_s) {
            /* The first seconds' mean takes only what is near gravity: a jolt or a tap in the
             * first samples would otherwise tilt the start (the low-pass after it does not
             * need this: it attenuates a jolt by its own bandwidth). Each sample counts by its
             * turn weight, its time too: a recording that starts in a fast turn (a servo's
             * first move) has its mean from the pose after it. */
            double wdt = wt * dt;
            if (fabs(g - 9.80665) <= START_ACC_TOL_MPS2 || s->acc_time + wdt >= p->tau_acc_s) {
                if (s->acc_n <= 0 && wt < 1e-12) wt = 1e-12; /* the first sets the mean */
                s->acc_n += wt;
                for (int i = 0; i < 3; i++)
                    s->acc_lp[i] += wt / s->acc_n * (a_I[i] - s->acc_lp[i]);
            }
            s->acc_time += wdt;
            if (s->acc_time >= p->tau_acc_s) lp_steady(s, s->acc_lp);
        } else if (wt >= 1) {
            lp_step(s, a_I);
        } else {
            /* the step blended with a hold: at weight 0 the state stays (gravity in I does not
             * move), at 1 it is the plain step */
            double z[3][2], y[3];
            memcpy(z, s->lp_z, sizeof(z));
            memcpy(y, s->acc_lp, sizeof(y));
            lp_step(s, a_I);
            for (int i = 0; i < 3; i++) {
                s->acc_lp[i] = y[i] + wt * (s->acc_lp[i] - y[i]);
                for (int j = 0; j < 2; j++) s->lp_z[i][j] = z[i][j] + wt * (s->lp_z[i][j] - z[i][j]);
            }
        }
        double n = norm3(s->acc_lp), dev2 = 0;
        for (int i = 0; i < 3; i++) {
            double d = a_I[i] / (g > 1e-9 ? g : 1) - s->acc_lp[i] / (n > 1e-9 ? n : 1);
            dev2 += d * d;
        }
        s->lin_dev2 += gain(dt, p->sig_acc_corr_s) * (dev2 - s->lin_dev2);
    }
    double n = norm3(s->acc_lp);
    if (n < 1e-9) return used;
    qrotate(s->q_acc, s->acc_lp, a_E);
    for (int i = 0; i < 3; i++) a_E[i] /= n;
    tilt_to_up(a_E, c);
    qmul(c, s->q_acc, s->q_acc);
    qnormalize(s->q_acc);
    if (p->bias_tau_motion_s > 0 && !s->rest && dt > 0) {
        /* the correction's rotation vector (E, horizontal) back in S: the bias error it implies */
        double r_E[3] = {2 * c[1], 2 * c[2], 0}, r_S[3], q6[4], q6c[4];
        qmul(s->q_acc, s->q_gyr, q6);
        q6c[0] = q6[0]; q6c[1] = -q6[1]; q6c[2] = -q6[2]; q6c[3] = -q6[3];
        qrotate(q6c, r_E, r_S);
        for (int i = 0; i < 3; i++) s->bias[i] -= r_S[i] / p->bias_tau_motion_s;
    }
    return used;
}

/* the field's norm and dip against the learned reference; returns 1 where the field is used */
static int field_check(state_t *s, const params_t *p, const double m_E[3], double dt,
                       int *disturbed) {
    double norm = norm3(m_E);
    double dip = asin(m_E[2] / norm);
    double k = gain(dt, p->mag_lp_tau_s);
    if (!s->mag_valid) {
        s->norm_lp = norm; s->dip_lp = dip;
        s->cand_norm = norm; s->cand_dip = dip;
        s->ref_norm = norm; s->ref_dip = dip;
        s->ref_set = 1; s->mag_valid = 1; s->mag_time = 0; s->reject_time = 0; s->ref_time = 0;
    } else {
        s->norm_lp += k * (norm - s->norm_lp);
        s->dip_lp += k * (dip - s->dip_lp);
    }
    if (s->ref_time < p->mag_init_s) {
        /* The first reference is the mean over the first mag_init_s, not the first sample: the
         * dip is measured against the inclination, which is still settling then (a recording
         * that starts with a jolt, a tap, a servo's first step would otherwise fix a dip that
         * is off by more than the tolerance, and reject the field for the whole recording). */
        s->ref_time += dt;
        double k0 = dt / s->ref_time;
        s->ref_norm += k0 * (s->norm_lp - s->ref_norm);
        s->ref_dip += k0 * (s->dip_lp - s->ref_dip);
        s->cand_norm = s->ref_norm; s->cand_dip = s->ref_dip;
        *disturbed = 0;
        return 1;
    }
    int ok = fabs(s->norm_lp - s->ref_norm) <= p->mag_norm_tol * s->ref_norm
             && fabs(s->dip_lp - s->ref_dip) <= p->mag_dip_tol_rad;
    *disturbed = !ok;
    if (ok) {
        double kr = gain(dt, p->mag_ref_tau_s);
        s->ref_norm += kr * (s->norm_lp - s->ref_norm);
        s->ref_dip += kr * (s->dip_lp - s->ref_dip);
        s->reject_time = 0; s->cand_time = 0;
        s->cand_norm = s->norm_lp; s->cand_dip = s->dip_lp;
        return 1;
    }
    s->reject_time += dt;
    /* a candidate reference: a field that stays the same while the sensor turns is homogeneous */
    int same = fabs(s->norm_lp - s->cand_norm) <= p->mag_norm_tol * s->cand_norm
               && fabs(s->dip_lp - s->cand_dip) <= p->mag_dip_tol_rad;
    if (same) {
        double kc = gain(dt, 1.0);
        s->cand_norm += kc * (s->norm_lp - s->cand_norm);
        s->cand_dip += kc * (s->dip_lp - s->cand_dip);
    } else {
        s->cand_norm = s->norm_lp; s->cand_dip = s->dip_lp; s->cand_time = 0;
    }
    double turning = norm3(s->rest_gyr_lp);
    if (same && turning >= p->mag_new_min_gyr_rad_s) s->cand_time += dt;
    if (s->cand_time >= p->mag_new_time_s || s->reject_time >= p->mag_max_reject_s) {
        int timed_out = s->cand_time < p->mag_new_time_s;
        s->ref_norm = timed_out ? s->norm_lp : s->cand_norm;
        s->ref_dip = timed_out ? s->dip_lp : s->cand_dip;
        s->reject_time = 0; s->cand_time = 0;
        s->mag_time = 0.5 * p->mag_init_s; /* converge faster to the new field, not from scratch */
        *disturbed = 0;
        return 1;
    }
    return 0;
}

static void heading(state_t *s, const params_t *p, const double m_E[3], double dt, double *k_out) {
    double target = atan2(m_E[0], m_E[1]);
    double k = gain(dt, p->tau_mag_s);
    s->mag_time += dt;
    if (!s->mag_started) {
        s->delta = target; s->mag_started = 1; s->mag_time = 0; k = 1;
    } else if (s->mag_time < p->mag_init_s) {
        double k0 = dt / (s->mag_time + dt); /* the mean over the first seconds */
        if (k0 > k) k = k0;
    }
    s->delta = wrap_pi(s->delta + k * wrap_pi(target - s->delta));
    *k_out = k;
}

static void start(state_t *s, const params_t *p, const double acc[3], double dt) {
    double a[3], n = norm3(acc);
    memset(s, 0, sizeof(*s));
    s->q_gyr[0] = 1;
    lp_coefficients(s, p, dt > 0 ? dt : 1.0 / 100);
    for (int i = 0; i < 3; i++) a[i] = acc[i] / (n > 1e-9 ? n : 1);
    tilt_to_up(a, s->q_acc);
    for (int i = 0; i < 3; i++) s->acc_lp[i] = acc[i];
    for (int i = 0; i < 3; i++) s->rest_acc_lp[i] = acc[i];
    s->rest_lp_set = fabs(n - 9.80665) <= START_ACC_TOL_MPS2;
    s->sig_inc = p->sig_inc0_rad;
    s->sig_head = M_PI / 2; /* no heading before the first field sample */
    s->sig_bias = p->sig_bias0_rad_s;
    s->started = 1;
}

enum { F_REST = 1, F_GRAVITY = 2, F_FIELD = 4, F_DISTURBED = 8, F_HEADING_FREE = 16 };

/* One sample. mag may be NULL (no magnetometer: heading free). out_q: q_world_sensor; out_sig:
 * total, inclination, heading 1 sigma (rad); returns the flags. */
int imulab_fusion_step(state_t *s, const params_t *p, const double gyr[3], const double acc[3],
                       const double *mag, double dt, double out_q[4], double out_sig[3]) {
    int flags = 0;
    if (!s->started) start(s, p, acc, dt);
    if (!(dt > 0)) dt = s->lp_dt;
    rest_detect(s, p, gyr, acc, dt);
    if (s->rest) { bias_at_rest(s, p, dt); flags |= F_REST; }
    else s->sig_bias = sqrt(s->sig_bias * s->sig_bias + p->sig_bias_walk * p->sig_bias_walk * dt);
    clamp_bias(s, p);
    double w[3] = {gyr[0] - s->bias[0], gyr[1] - s->bias[1], gyr[2] - s->bias[2]};
    strapdown(s, w, dt);
    /* sigma, the prediction: a bias error turns the estimate linearly in time */
    double w_E[3], q6p[4];
    qmul(s->q_acc, s->q_gyr, q6p);
    qrotate(q6p, w, w_E);
    s->sig_inc += (M_SQRT2 * s->sig_bias + p->sig_gyr_scale * hypot(w_E[0], w_E[1])) * dt;
    s->sig_head += (s->sig_bias + p->sig_gyr_scale * fabs(w_E[2])) * dt;
    double wt = turn_weight(s, p, w, dt);
    if (inclination(s, p, acc, wt, dt)) flags |= F_GRAVITY;
    double ka = wt * dt / p->tau_acc_s; /* held in a fast turn: the strapdown's sigma grows */
    double r_acc = (1e-6 + s->lin_dev2) * 2 * p->sig_acc_corr_s / dt;
    s->sig_inc = sqrt((1 - ka) * (1 - ka) * s->sig_inc * s->sig_inc + ka * ka * r_acc);

    double q6[4];
    qmul(s->q_acc, s->q_gyr, q6);
    if (!s->gravity_set && (s->acc_n >= 1 || s->acc_time >= p->tau_acc_s)) {
        /* The first still sample's worth of gravity: until now the inclination was a jolt's
         * or a fast turn's (a recording that starts in one, a servo's first move), so the
         * field's heading, norm and dip start again from here, not from means that kept
         * what was measured against it. */
        s->gravity_set = 1;
        s->mag_started = 0;
        s->mag_valid = 0;
    }
    if (mag != NULL && norm3(mag) > 0 && isfinite(mag[0])) {
        double m_E[3];
        int disturbed = 0;
        qrotate(q6, mag, m_E);
        if (field_check(s, p, m_E, dt, &disturbed)) {
            double km = 0;
            heading(s, p, m_E, dt, &km);
            double mh = hypot(m_E[0], m_E[1]) / norm3(m_E);
            double dev = (s->norm_lp - s->ref_norm) / s->ref_norm;
            double ddip = s->dip_lp - s->ref_dip;
            double r_dir = p->sig_mag_dir_rad / (mh > 0.05 ? mh : 0.05);
            double r_mag = (r_dir * r_dir + dev * dev + ddip * ddip) * 2 * p->sig_acc_corr_s / dt;
            if (km >= 1) s->sig_head = sqrt(r_dir * r_dir + s->sig_inc * s->sig_inc);
            else s->sig_head = sqrt((1 - km) * (1 - km) * s->sig_head * s->sig_head + km * km * r_mag);
            flags |= F_FIELD;
        }
        if (disturbed) flags |= F_DISTURBED;
    } else {
        flags |= F_HEADING_FREE;
    }
    if (s->sig_head > M_PI) s->sig_head = M_PI;
    double rz[4] = {cos(0.5 * s->delta), 0, 0, sin(0.5 * s->delta)};
    qmul(rz, q6, out_q);
    qnormalize(out_q);
    if (out_q[0] < 0) { out_q[0] = -out_q[0]; out_q[1] = -out_q[1]; out_q[2] = -out_q[2]; out_q[3] = -out_q[3]; }
    double fl = p->sig_floor_rad;
    out_sig[1] = sqrt(s->sig_inc * s->sig_inc + fl * fl);
    out_sig[2] = (flags & F_HEADING_FREE) ? NAN : sqrt(s->sig_head * s->sig_head + fl * fl);
    out_sig[0] = (flags & F_HEADING_FREE) ? out_sig[1]
                                          : sqrt(out_sig[1] * out_sig[1] + out_sig[2] * out_sig[2]);
    return flags;
}

/* n samples: gyr, acc (n x 3), mag (n x 3 or NULL), dt (n); q (n x 4), sig (n x 3), flags (n) */
void imulab_fusion_run(state_t *s, const params_t *p, long n, const double *gyr, const double *acc,
                       const double *mag, const double *dt, double *q, double *sig, int *flags) {
    for (long i = 0; i < n; i++)
        flags[i] = imulab_fusion_step(s, p, gyr + 3 * i, acc + 3 * i, mag ? mag + 3 * i : NULL,
                                      dt[i], q + 4 * i, sig + 3 * i);
}

#ifdef IMULAB_PYMODULE
/* Built by the install as a Python extension so pip compiles it; Python loads it with ctypes. */
#include <Python.h>
static struct PyModuleDef core_module = {PyModuleDef_HEAD_INIT, "_core", NULL, -1, NULL};
PyMODINIT_FUNC PyInit__core(void) { return PyModule_Create(&core_module); }
#endif
