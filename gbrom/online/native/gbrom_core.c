/*
 * gbrom_core.c: right-hand side, Jacobian and outputs of the hyper-reduced rotor-bearing model.
 *
 * This is a line-by-line port of gbrom.rom.hrom.HyperReducedModel (its per-group evaluation path), of
 * gbrom.physics.film_coefficients.film_coefficients and of gbrom.physics.rotor.RotorModel. The floating-point
 * expressions follow the Python ones term by term (same operand order, pow() where Python uses **) so that
 * both sides agree to round-off; only the order of the long sums (the operator contractions) differs.
 * Build with -ffp-contract=off: a fused multiply-add would change the rounding of those expressions.
 */
#include "gbrom_core.h"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

enum { ROTOR = 9, N_PARAMS = 21, N_FAMILIES = 5 };
enum { FAM_FV = 0, FAM_U = 1, FAM_V = 2, FAM_W = 3, FAM_G = 4 }; /* order of FAMILIES in hrom.py */
/* parameter block (export.py PARAMETER_NAMES) */
enum {
    P_MASS, P_RADIUS, P_IP, P_IT, P_CLEARANCE, P_VISCOSITY, P_GRAVITY, P_ALPHA, P_DEPTH, P_BETA, P_SIGN,
    P_ARM1, P_ARM2, P_U1, P_U2, P_PHASE1, P_PHASE2, P_GROWTH, P_POISSON, P_DENSITY, P_YOUNG
};
/* The NumPy model rejects a trial state when the film at a sampled node is below this (hrom._MIN_TRIAL_FILM). */
static const double MIN_TRIAL_FILM = 1e-6;

typedef struct {
    int n_bearings, bearing[2]; /* 1-based bearing numbers */
    int r, rg, m_fv, nb, npairs;
    int s[N_FAMILIES];                                 /* samples per family */
    int film_off, gamma_off;                           /* positions of the group's coordinates in y */
    const int64_t *fam_f[N_FAMILIES], *fam_pos[N_FAMILIES]; /* function index, node index per sample */
    const double *edge, *linear, *cs, *quad, *iface, *isrc, *force;
    double psi_scale;
    int force_rows[4];
    /* workspace */
    double *pb, *pairs, *val[N_FAMILIES], *dval[N_FAMILIES]; /* sampled values and d/dq (s x 4) */
    double *Gv, *Msp, *cu, *qp, *ck, *cf, *Jpsi, *Kw, *Qg, *de_dq;
} group_t;

struct gbrom_model {
    char *buffer; /* owned copy of the exported file; the operator pointers point into it */
    int n_groups, n_state, n_nodes, n_alg, n_fom_diff;
    const double *par;
    const int64_t *node_bearing;
    const double *node_cos, *node_sin;
    group_t group[2];
    double E[4][4]; /* [eps_x1, eps_y1, eps_x2, eps_y2] = E q */
    /* reference scales and nondimensional groups (NondimensionalGroups) */
    int has_reference;
    double w_ref, p_ref, lam_ref, sigma, force_scale, moment_scale, mass, weight, It, Ip;
    /* instant conditions (RotorModel.conditions) */
    int has_inputs;
    double couette, cs, pe, growth, speed_ratio, ext[4], imb_rad[2], imb_tan[2];
    /* coefficient functions at the sampled nodes, node-major */
    double *H, *fv, *g, *u, *v, *w;
    double *d_fv, *d_g, *d_u, *d_v, *d_w; /* [node][2][k] */
    double *dF;                           /* d(bearing forces)/dy, 4 x n */
};

int gbrom_format_version(void) { return GBROM_FORMAT_VERSION; }

const char *gbrom_status_text(int status) {
    switch (status) {
    case GBROM_OK: return "ok";
    case GBROM_REJECTED: return "non-positive film thickness in a trial state";
    case GBROM_BAD_INPUT: return "input out of range";
    case GBROM_BAD_FORMAT: return "not a gbrom_core model of this format version";
    case GBROM_NO_MEMORY: return "out of memory";
    default: return "unknown status";
    }
}

/* ------------------------------------------------------------------------------------------------ loading */
typedef struct {
    const char *p, *end;
    int ok;
} reader_t;

static const void *take(reader_t *rd, size_t count) {
    size_t bytes = 8 * count; /* every field of the layout is 8 bytes wide */
    if (!rd->ok || (size_t)(rd->end - rd->p) < bytes || count > ((size_t)1 << 40)) {
        rd->ok = 0;
        return NULL;
    }
    const void *out = rd->p;
    rd->p += bytes;
    return out;
}

static int64_t take_int(reader_t *rd) {
    const int64_t *v = take(rd, 1);
    return v ? *v : -1;
}

static double *alloc(size_t count, int *ok) {
    double *p = calloc(count ? count : 1, sizeof(double));
    if (!p) *ok = 0;
    return p;
}

static void group_free(group_t *g) {
    free(g->pb); free(g->pairs);
    for (int k = 0; k < N_FAMILIES; k++) { free(g->val[k]); free(g->dval[k]); }
    free(g->Gv); free(g->Msp); free(g->cu); free(g->qp); free(g->ck); free(g->cf);
    free(g->Jpsi); free(g->Kw); free(g->Qg); free(g->de_dq);
}

void gbrom_model_free(gbrom_model *m) {
    if (!m) return;
    for (int k = 0; k < 2; k++) group_free(&m->group[k]);
    free(m->H); free(m->fv); free(m->g); free(m->u); free(m->v); free(m->w);
    free(m->d_fv); free(m->d_g); free(m->d_u); free(m->d_v); free(m->d_w); free(m->dF);
    free(m->buffer);
    free(m);
}

static int read_group(reader_t *rd, gbrom_model *m, group_t *g) {
    int64_t h[13];
    for (int k = 0; k < 13; k++) h[k] = take_int(rd);
    if (!rd->ok) return 0;
    g->n_bearings = (int)h[0];
    g->bearing[0] = (int)h[1];
    g->bearing[1] = (int)h[2];
    g->r = (int)h[3]; g->rg = (int)h[4]; g->m_fv = (int)h[5];
    for (int k = 0; k < N_FAMILIES; k++) g->s[k] = (int)h[6 + k];
    g->film_off = (int)h[11]; g->gamma_off = (int)h[12];
    if (g->n_bearings < 1 || g->n_bearings > 2 || g->r < 1 || g->rg < 1 || g->m_fv < 1) return 0;
    for (int b = 0; b < g->n_bearings; b++)
        if (g->bearing[b] != 1 && g->bearing[b] != 2) return 0;
    for (int k = 0; k < N_FAMILIES; k++)
        if (g->s[k] < 1 || g->s[k] > 100000) return 0;
    if (g->film_off < ROTOR || g->film_off + g->r > m->n_state || g->gamma_off < ROTOR
        || g->gamma_off + g->rg > m->n_state)
        return 0;
    g->nb = g->m_fv + g->r + g->rg;
    g->npairs = g->nb * (g->nb + 1) / 2;
    static const int n_functions[N_FAMILIES] = {1, 3, 9, 4, 1};
    for (int k = 0; k < N_FAMILIES; k++) {
        g->fam_f[k] = take(rd, g->s[k]);
        g->fam_pos[k] = take(rd, g->s[k]);
        if (!rd->ok) return 0;
        for (int i = 0; i < g->s[k]; i++)
            if (g->fam_f[k][i] < 0 || g->fam_f[k][i] >= n_functions[k] || g->fam_pos[k][i] < 0
                || g->fam_pos[k][i] >= m->n_nodes)
                return 0;
    }
    int nb = g->nb, nf = 2 * g->n_bearings;
    g->edge = take(rd, (size_t)g->m_fv * g->s[FAM_FV]);
    g->linear = take(rd, (size_t)g->r * nb);
    g->cs = take(rd, (size_t)g->r * g->s[FAM_U] * nb);
    g->quad = take(rd, (size_t)g->r * g->s[FAM_V] * g->npairs);
    g->iface = take(rd, (size_t)g->rg * g->s[FAM_W] * nb);
    g->isrc = take(rd, (size_t)g->rg * g->s[FAM_W]);
    g->force = take(rd, (size_t)nf * g->s[FAM_G] * nb);
    const double *ps = take(rd, 1);
    if (!rd->ok) return 0;
    g->psi_scale = *ps;
    for (int b = 0; b < g->n_bearings; b++) {
        g->force_rows[2 * b] = 2 * (g->bearing[b] - 1);
        g->force_rows[2 * b + 1] = 2 * (g->bearing[b] - 1) + 1;
    }
    int ok = 1;
    g->pb = alloc(nb, &ok);
    g->pairs = alloc(g->npairs, &ok);
    for (int k = 0; k < N_FAMILIES; k++) {
        g->val[k] = alloc(g->s[k], &ok);
        g->dval[k] = alloc(4 * (size_t)g->s[k], &ok);
    }
    g->Gv = alloc(g->npairs, &ok);
    g->Msp = alloc(nb, &ok);
    g->cu = alloc(g->s[FAM_U], &ok);
    g->qp = alloc(g->s[FAM_V], &ok);
    g->ck = alloc(g->s[FAM_W], &ok);
    g->cf = alloc((size_t)nf * g->s[FAM_G], &ok);
    g->Jpsi = alloc(nb, &ok);
    g->Kw = alloc(nb, &ok);
    g->Qg = alloc((size_t)nf * nb, &ok);
    g->de_dq = alloc(4 * (size_t)g->m_fv, &ok);
    return ok ? 1 : -1;
}

int gbrom_model_load(const void *buffer, size_t size, gbrom_model **out) {
    *out = NULL;
    if (!buffer || size < 56 || memcmp(buffer, "GBROMCR", 8) != 0) return GBROM_BAD_FORMAT;
    gbrom_model *m = calloc(1, sizeof *m);
    if (!m) return GBROM_NO_MEMORY;
    /* malloc'ed memory is 8-byte aligned and every field is 8 bytes: the arrays can be used in place */
    m->buffer = malloc(size);
    if (!m->buffer) { free(m); return GBROM_NO_MEMORY; }
    memcpy(m->buffer, buffer, size);
    reader_t rd = {m->buffer + 8, m->buffer + size, 1};
    int64_t version = take_int(&rd), n_groups = take_int(&rd), n_state = take_int(&rd);
    int64_t n_nodes = take_int(&rd), n_params = take_int(&rd), n_fom = take_int(&rd);
    int status = GBROM_BAD_FORMAT;
    if (!rd.ok || version != GBROM_FORMAT_VERSION || n_groups < 1 || n_groups > 2 || n_state <= ROTOR
        || n_state > 100000 || n_nodes < 1 || n_nodes > 100000 || n_params != N_PARAMS || n_fom < 1)
        goto fail;
    m->n_groups = (int)n_groups; m->n_state = (int)n_state; m->n_nodes = (int)n_nodes;
    m->n_fom_diff = (int)n_fom;
    m->par = take(&rd, N_PARAMS);
    m->node_bearing = take(&rd, m->n_nodes);
    m->node_cos = take(&rd, m->n_nodes);
    m->node_sin = take(&rd, m->n_nodes);
    if (!rd.ok) goto fail;
    for (int i = 0; i < m->n_nodes; i++)
        if (m->node_bearing[i] != 0 && m->node_bearing[i] != 1) goto fail;
    int r_total = 0;
    for (int k = 0; k < m->n_groups; k++) {
        int res = read_group(&rd, m, &m->group[k]);
        if (res == -1) { status = GBROM_NO_MEMORY; goto fail; }
        if (res == 0) goto fail;
        r_total += m->group[k].r;
        m->n_alg += m->group[k].rg;
    }
    if (rd.p != rd.end || ROTOR + r_total + m->n_alg != m->n_state) goto fail;
    const double a1 = m->par[P_ARM1], a2 = m->par[P_ARM2];
    const double E[4][4] = {{1, 0, 0, -a1}, {0, 1, a1, 0}, {1, 0, 0, a2}, {0, 1, -a2, 0}};
    memcpy(m->E, E, sizeof E);
    int ok = 1;
    size_t n = m->n_nodes;
    m->H = alloc(n, &ok); m->fv = alloc(n, &ok); m->g = alloc(n, &ok);
    m->u = alloc(3 * n, &ok); m->v = alloc(9 * n, &ok); m->w = alloc(4 * n, &ok);
    m->d_fv = alloc(2 * n, &ok); m->d_g = alloc(2 * n, &ok);
    m->d_u = alloc(6 * n, &ok); m->d_v = alloc(18 * n, &ok); m->d_w = alloc(8 * n, &ok);
    m->dF = alloc(4 * (size_t)m->n_state, &ok);
    if (!ok) { status = GBROM_NO_MEMORY; goto fail; }
    *out = m;
    return GBROM_OK;
fail:
    gbrom_model_free(m);
    return status;
}

int gbrom_model_load_file(const char *path, gbrom_model **out) {
    *out = NULL;
    FILE *fp = fopen(path, "rb");
    if (!fp) return GBROM_BAD_FORMAT;
    char *buf = NULL;
    long size = -1;
    if (fseek(fp, 0, SEEK_END) == 0) size = ftell(fp);
    int status = GBROM_BAD_FORMAT;
    if (size > 0 && fseek(fp, 0, SEEK_SET) == 0) {
        buf = malloc((size_t)size);
        if (!buf) status = GBROM_NO_MEMORY;
        else if (fread(buf, 1, (size_t)size, fp) == (size_t)size) status = gbrom_model_load(buf, (size_t)size, out);
    }
    free(buf);
    fclose(fp);
    return status;
}

int gbrom_state_size(const gbrom_model *m) { return m->n_state; }
int gbrom_algebraic_size(const gbrom_model *m) { return m->n_alg; }

/* ------------------------------------------------------------------------------------------------ inputs */
double gbrom_ambient_pressure(const gbrom_model *m, double speed, double lam) {
    const double *p = m->par;
    return 6.0 * p[P_VISCOSITY] * speed * (p[P_RADIUS] * p[P_RADIUS]) / (lam * (p[P_CLEARANCE] * p[P_CLEARANCE]));
}

int gbrom_set_reference(gbrom_model *m, double w, double pr) {
    if (!(isfinite(w) && w > 0 && isfinite(pr) && pr > 0)) return GBROM_BAD_INPUT;
    const double *p = m->par;
    const double c = p[P_CLEARANCE], R = p[P_RADIUS], R2 = R * R;
    m->w_ref = w;
    m->p_ref = pr;
    /* NondimensionalGroups: Λ_ref = 6 μ ω_ref R²/(p_ref c²), σ = 2 Λ_ref, force scale p_ref R², ... */
    m->lam_ref = 6.0 * p[P_VISCOSITY] * w * R2 / (pr * (c * c));
    m->sigma = 2.0 * m->lam_ref;
    m->force_scale = pr * R2;
    m->moment_scale = pr * pow(R, 3.0);
    m->mass = p[P_MASS] * c * (w * w) / (pr * R2);
    m->weight = p[P_MASS] * p[P_GRAVITY] / (pr * R2);
    m->It = p[P_IT] * c * (w * w) / (pr * pow(R, 4.0));
    m->Ip = p[P_IP] * c * (w * w) / (pr * pow(R, 4.0));
    m->has_reference = 1;
    m->has_inputs = 0; /* the conditions depend on the scales */
    return GBROM_OK;
}

int gbrom_set_inputs(gbrom_model *m, double w, double lam, double dw, double fx, double fy, double mx, double my,
                     int imbalance) {
    if (!m->has_reference) return GBROM_BAD_INPUT;
    if (!(isfinite(w) && w > 0 && isfinite(lam) && lam > 0 && isfinite(dw) && isfinite(fx) && isfinite(fy)
          && isfinite(mx) && isfinite(my)))
        return GBROM_BAD_INPUT;
    const double *p = m->par;
    /* RotorModel.conditions */
    double s = w / m->w_ref;
    m->speed_ratio = s;
    m->couette = m->lam_ref * s;
    m->cs = p[P_SIGN] * m->couette;
    m->pe = gbrom_ambient_pressure(m, w, lam) / m->p_ref;
    double rg = 0.0;
    if (p[P_GROWTH] != 0.0)
        rg = (1.0 - p[P_POISSON]) * p[P_DENSITY] * (w * w) * pow(p[P_RADIUS], 3.0) / (4.0 * p[P_YOUNG]);
    m->growth = rg / p[P_CLEARANCE];
    m->ext[0] = fx / m->force_scale;
    m->ext[1] = fy / m->force_scale;
    m->ext[2] = mx / m->moment_scale;
    m->ext[3] = my / m->moment_scale;
    for (int i = 0; i < 2; i++) {
        double U = imbalance ? p[P_U1 + i] / m->force_scale : 0.0;
        m->imb_rad[i] = U * (w * w);
        m->imb_tan[i] = U * dw;
    }
    m->has_inputs = 1;
    return GBROM_OK;
}

int gbrom_mass_diagonal(const gbrom_model *m, double *M) {
    if (!m->has_reference) return GBROM_BAD_INPUT;
    for (int i = 0; i < m->n_state; i++) M[i] = 0.0;
    for (int i = 0; i < 4; i++) M[i] = 1.0;
    M[4] = M[5] = m->mass;
    M[6] = M[7] = m->It;
    M[8] = 1.0;
    for (int i = ROTOR; i < m->n_state - m->n_alg; i++) M[i] = m->sigma;
    return GBROM_OK;
}

int gbrom_tolerances(const gbrom_model *m, double rtol, double atol, double *rt, double *at) {
    int n_rom = m->n_state - m->n_alg;
    double c = sqrt((double)m->n_fom_diff / (double)n_rom);
    for (int i = 0; i < m->n_state; i++) { rt[i] = c * rtol; at[i] = c * atol; }
    for (int k = 0; k < m->n_groups; k++) {
        const group_t *g = &m->group[k];
        /* film coordinates: absolute scale from the RMS nodal ψ (see HyperReducedModel.tolerances) */
        for (int i = 0; i < g->r; i++) { rt[g->film_off + i] = 0.0; at[g->film_off + i] = c * rtol * g->psi_scale; }
        for (int i = 0; i < g->rg; i++) { rt[g->gamma_off + i] = 0.0; at[g->gamma_off + i] = c * rtol * g->psi_scale; }
    }
    return GBROM_OK;
}

/* ------------------------------------------------------------------------------------------------ physics */
static void eccentricities(const gbrom_model *m, const double *q, double ecc[4]) {
    for (int i = 0; i < 4; i++) ecc[i] = m->E[i][0] * q[0] + m->E[i][1] * q[1] + m->E[i][2] * q[2] + m->E[i][3] * q[3];
}

/*
 * film_coefficients at node i of the sampled set (same fused closed form as the Python, same operand order).
 * With x = 1/H, y = 1/H_g, S = αy³ + (1−α)x³, T = αy² + (1−α)x²: K_⊥ = 1/S, K_∥ = αH_g³ + (1−α)H³, and the
 * coefficients u, v, w of the ψ-form follow; with derivatives, their partials in (ε_x, ε_y) by the chain rule
 * through ∂(H, H', H'')/∂ε_x = (−cos, sin, cos), ∂/∂ε_y = (−sin, −cos, sin).
 */
static void coefficients_at(gbrom_model *m, int i, double ex, double ey, int derivatives) {
    const double *p = m->par;
    const double c = m->node_cos[i], s = m->node_sin[i];
    const double H = 1.0 - m->growth - ex * c - ey * s;
    const double dH = ex * s - ey * c;
    const double d2H = ex * c + ey * s;
    const double a = p[P_ALPHA], b = 1.0 - a, depth = p[P_DEPTH];
    const double sb = sin(p[P_BETA]), cb = cos(p[P_BETA]);
    const double s2 = sb * sb, c2 = cb * cb, sc = sb * cb;
    const double Hg = H + depth;
    const double x = 1.0 / H, y = 1.0 / Hg;
    const double x2 = x * x, y2 = y * y, x3 = x2 * x, y3 = y2 * y, x4 = x3 * x, y4 = y3 * y;
    const double S = a * y3 + b * x3;
    const double T = a * y2 + b * x2;
    const double S1 = -3.0 * (a * y4 + b * x4);
    const double kp = 1.0 / S;
    const double kp1 = -S1 * kp * kp;
    const double f_v = H + a * depth;
    const double kq = a * pow(Hg, 3.0) + b * pow(H, 3.0);
    const double kq1 = 3.0 * (a * Hg * Hg + b * H * H);
    const double f_t = kq * c2 + kp * s2;
    const double f_t1 = kq1 * c2 + kp1 * s2;
    const double f_z = kq * s2 + kp * c2;
    const double f_c = (kq - kp) * sc;
    const double f_c1 = (kq1 - kp1) * sc;
    const double f_s = (f_v - T * kp) * sb;
    const double f_s1 = (3.0 - T * kp1) * sb;
    const double g = 1.0 / f_v, g2 = g * g, g3 = g2 * g, g4 = g3 * g;
    const double A = f_t * g2;
    const double B = f_t1 * g2 - 4.0 * f_t * g3;
    const double C = -f_t * g3;
    const double C1 = -f_t1 * g3 + 3.0 * f_t * g4;
    const double E = f_c * g2;
    const double F = f_c1 * g2 - 4.0 * f_c * g3;
    const double G = f_z * g2;
    const double fsg = f_s * g;
    const double fsg1 = f_s1 * g - f_s * g2;
    const double fcg = f_c * g;
    const double fcgH = -f_c * g2;
    double *u = m->u + 3 * i, *v = m->v + 9 * i, *w = m->w + 4 * i;
    m->H[i] = H;
    m->fv[i] = f_v;
    m->g[i] = g;
    u[0] = sb * fsg;
    u[1] = (sb * dH) * fsg1;
    u[2] = -cb * fsg;
    v[0] = A;
    v[1] = A;
    v[2] = dH * B;
    v[3] = dH * dH * C1 + d2H * C;
    v[4] = 2.0 * E;
    v[5] = v[4];
    v[6] = dH * F;
    v[7] = G;
    v[8] = G;
    w[0] = cb * f_s;
    w[1] = fcg;
    w[2] = dH * fcgH;
    w[3] = f_z * g;
    if (!derivatives) return;

    const double x5 = x4 * x, y5 = y4 * y;
    const double S2 = 12.0 * (a * y5 + b * x5);
    const double kp2 = (-S2 + 2.0 * S1 * S1 * kp) * kp * kp;
    const double kq2 = 6.0 * f_v;
    const double f_t2 = kq2 * c2 + kp2 * s2;
    const double f_z1 = kq1 * s2 + kp1 * c2;
    const double f_c2 = (kq2 - kp2) * sc;
    const double f_s2 = (2.0 * S * kp1 - T * kp2) * sb;
    const double g5 = g4 * g;
    const double A1 = f_t1 * g2 - 2.0 * f_t * g3;
    const double B1 = f_t2 * g2 - 6.0 * f_t1 * g3 + 12.0 * f_t * g4;
    const double C2 = -f_t2 * g3 + 6.0 * f_t1 * g4 - 12.0 * f_t * g5;
    const double E1 = f_c1 * g2 - 2.0 * f_c * g3;
    const double F1 = f_c2 * g2 - 6.0 * f_c1 * g3 + 12.0 * f_c * g4;
    const double G1 = f_z1 * g2 - 2.0 * f_z * g3;
    const double fsg2 = f_s2 * g - 2.0 * f_s1 * g2 + 2.0 * f_s * g3;
    const double fcg1 = f_c1 * g - f_c * g2;
    const double fcgH1 = -f_c1 * g2 + 2.0 * f_c * g3;
    const double fzg1 = f_z1 * g - f_z * g2;
    /* partials with respect to (H, H', H''): pu[j][k] = ∂u_k/∂(H, H', H'')_j */
    double pu[3][3] = {{0}}, pv[3][9] = {{0}}, pw[3][4] = {{0}};
    pu[0][0] = sb * fsg1;
    pu[0][1] = (sb * dH) * fsg2;
    pu[1][1] = sb * fsg1;
    pu[0][2] = -cb * fsg1;
    pv[0][0] = A1;
    pv[0][1] = A1;
    pv[0][2] = dH * B1;
    pv[1][2] = B;
    pv[0][3] = dH * dH * C2 + d2H * C1;
    pv[1][3] = 2.0 * dH * C1;
    pv[2][3] = C;
    pv[0][4] = 2.0 * E1;
    pv[0][5] = pv[0][4];
    pv[0][6] = dH * F1;
    pv[1][6] = F;
    pv[0][7] = G1;
    pv[0][8] = G1;
    pw[0][0] = cb * f_s1;
    pw[0][1] = fcg1;
    pw[0][2] = dH * fcgH1;
    pw[1][2] = fcgH;
    pw[0][3] = fzg1;
    const double chain[2][3] = {{-c, s, c}, {-s, -c, s}};
    for (int e = 0; e < 2; e++) {
        const double *ch = chain[e];
        for (int k = 0; k < 3; k++) m->d_u[(2 * i + e) * 3 + k] = ch[0] * pu[0][k] + ch[1] * pu[1][k] + ch[2] * pu[2][k];
        for (int k = 0; k < 9; k++) m->d_v[(2 * i + e) * 9 + k] = ch[0] * pv[0][k] + ch[1] * pv[1][k] + ch[2] * pv[2][k];
        for (int k = 0; k < 4; k++) m->d_w[(2 * i + e) * 4 + k] = ch[0] * pw[0][k] + ch[1] * pw[1][k] + ch[2] * pw[2][k];
    }
    m->d_fv[2 * i] = -c;
    m->d_fv[2 * i + 1] = -s;
    m->d_g[2 * i] = c * g2;
    m->d_g[2 * i + 1] = s * g2;
}

/* Coefficients at every sampled node; GBROM_REJECTED when a film thickness is not positive (StepRejected). */
static int sample_coefficients(gbrom_model *m, const double *y, int derivatives) {
    if (!m->has_inputs) return GBROM_BAD_INPUT;
    double ecc[4];
    eccentricities(m, y, ecc);
    int ok = 1;
    for (int i = 0; i < m->n_nodes; i++) {
        int b = (int)m->node_bearing[i];
        coefficients_at(m, i, ecc[2 * b], ecc[2 * b + 1], derivatives);
        if (!(m->H[i] > MIN_TRIAL_FILM)) ok = 0;
    }
    return ok ? GBROM_OK : GBROM_REJECTED;
}

/* Sampled values of each family for one group (HyperReducedModel._values) and, optionally, d/dq (s x 4). */
static void group_values(gbrom_model *m, group_t *g, int derivatives) {
    for (int k = 0; k < N_FAMILIES; k++) {
        for (int j = 0; j < g->s[k]; j++) {
            int f = (int)g->fam_f[k][j], i = (int)g->fam_pos[k][j];
            double val, d0, d1;
            switch (k) {
            case FAM_FV: val = m->fv[i]; d0 = m->d_fv[2 * i]; d1 = m->d_fv[2 * i + 1]; break;
            case FAM_G: val = m->g[i]; d0 = m->d_g[2 * i]; d1 = m->d_g[2 * i + 1]; break;
            case FAM_U: val = m->u[3 * i + f]; d0 = m->d_u[6 * i + f]; d1 = m->d_u[6 * i + 3 + f]; break;
            case FAM_V: val = m->v[9 * i + f]; d0 = m->d_v[18 * i + f]; d1 = m->d_v[18 * i + 9 + f]; break;
            default: val = m->w[4 * i + f]; d0 = m->d_w[8 * i + f]; d1 = m->d_w[8 * i + 4 + f]; break;
            }
            g->val[k][j] = val;
            if (derivatives) {
                /* chain rule through the bearing eccentricities of the node's bearing: rows 2b, 2b+1 of E */
                int b = (int)m->node_bearing[i];
                for (int q = 0; q < 4; q++) g->dval[k][4 * j + q] = d0 * m->E[2 * b][q] + d1 * m->E[2 * b + 1][q];
            }
        }
    }
}

/* Four partial sums: the long contractions are latency-bound with a single accumulator. */
static double dot(const double *a, const double *b, int n) {
    double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
    int i = 0;
    for (; i + 4 <= n; i += 4) {
        s0 += a[i] * b[i];
        s1 += a[i + 1] * b[i + 1];
        s2 += a[i + 2] * b[i + 2];
        s3 += a[i + 3] * b[i + 3];
    }
    for (; i < n; i++) s0 += a[i] * b[i];
    return (s0 + s1) + (s2 + s3);
}

/* ψ̄_r = [P_edge (PᵀU_fv)⁺ f_v,s ; a ; b] and, for the quadratic term, its symmetric pairs ψ̄_i ψ̄_j (i <= j). */
static void group_psi_bar(const gbrom_model *m, group_t *g, const double *y) {
    for (int i = 0; i < g->m_fv; i++)
        g->pb[i] = m->pe * dot(g->edge + (size_t)i * g->s[FAM_FV], g->val[FAM_FV], g->s[FAM_FV]);
    for (int i = 0; i < g->r; i++) g->pb[g->m_fv + i] = y[g->film_off + i];
    for (int i = 0; i < g->rg; i++) g->pb[g->m_fv + g->r + i] = y[g->gamma_off + i];
    int p = 0;
    for (int i = 0; i < g->nb; i++)
        for (int j = i; j < g->nb; j++) g->pairs[p++] = g->pb[i] * g->pb[j];
}

/* Film and mid-plane rows of one group, and its bearing forces added into forces[4]. */
static void group_rhs(const gbrom_model *m, group_t *g, double *f, double forces[4]) {
    const int nb = g->nb, sv = g->s[FAM_V], su = g->s[FAM_U], sw = g->s[FAM_W], sg = g->s[FAM_G];
    for (int a = 0; a < g->r; a++) {
        /* σ a' = −Λ_c A_r ψ̄ + c_s F_r (u_s ⊗ ψ̄) + G_r (v_s ⊗ ψ̄ ⊗ ψ̄) */
        const double *Q = g->quad + (size_t)a * sv * g->npairs;
        double film = 0.0;
        for (int s = 0; s < sv; s++) film += dot(Q + (size_t)s * g->npairs, g->pairs, g->npairs) * g->val[FAM_V][s];
        const double *CS = g->cs + (size_t)a * su * nb;
        double lin_cs = 0.0;
        for (int s = 0; s < su; s++) lin_cs += (m->cs * dot(CS + (size_t)s * nb, g->pb, nb)) * g->val[FAM_U][s];
        film += lin_cs;
        film -= m->couette * dot(g->linear + (size_t)a * nb, g->pb, nb);
        f[g->film_off + a] = film;
    }
    for (int a = 0; a < g->rg; a++) {
        /* 0 = K_r (w_s ⊗ ψ̄) − c_s S_r w_s */
        const double *K = g->iface + (size_t)a * sw * nb;
        double mid = 0.0;
        for (int s = 0; s < sw; s++) mid += dot(K + (size_t)s * nb, g->pb, nb) * g->val[FAM_W][s];
        f[g->gamma_off + a] = mid - m->cs * dot(g->isrc + (size_t)a * sw, g->val[FAM_W], sw);
    }
    for (int r = 0; r < 2 * g->n_bearings; r++) {
        /* F̄ = Q_r (g_s ⊗ ψ̄) */
        const double *Fo = g->force + (size_t)r * sg * nb;
        double acc = 0.0;
        for (int s = 0; s < sg; s++) acc += dot(Fo + (size_t)s * nb, g->pb, nb) * g->val[FAM_G][s];
        forces[g->force_rows[r]] += acc;
    }
}

static void imbalance_forces(const gbrom_model *m, double angle, double out[4], double dout[4]) {
    for (int i = 0; i < 2; i++) {
        double ph = angle + m->par[P_PHASE1 + i];
        double c = cos(ph), s = sin(ph);
        out[2 * i] = m->imb_rad[i] * c + m->imb_tan[i] * s;
        out[2 * i + 1] = m->imb_rad[i] * s - m->imb_tan[i] * c;
        if (dout) {
            dout[2 * i] = -m->imb_rad[i] * s + m->imb_tan[i] * c;
            dout[2 * i + 1] = m->imb_rad[i] * c + m->imb_tan[i] * s;
        }
    }
}

/* Generalised force T F = Eᵀ F of bearing-plane forces F (virtual work). */
static void generalized(const gbrom_model *m, const double F[4], double Q[4]) {
    for (int i = 0; i < 4; i++) Q[i] = m->E[0][i] * F[0] + m->E[1][i] * F[1] + m->E[2][i] * F[2] + m->E[3][i] * F[3];
}

int gbrom_rhs(gbrom_model *m, const double *y, double *f) {
    int st = sample_coefficients(m, y, 0);
    if (st != GBROM_OK) return st;
    double forces[4] = {0, 0, 0, 0};
    for (int k = 0; k < m->n_groups; k++) {
        group_t *g = &m->group[k];
        group_values(m, g, 0);
        group_psi_bar(m, g, y);
        group_rhs(m, g, f, forces);
    }
    /* rotor rows (RotorModel.generalized_forces) */
    double imb[4], F[4], Q[4];
    imbalance_forces(m, y[8], imb, NULL);
    for (int i = 0; i < 4; i++) F[i] = forces[i] + imb[i];
    generalized(m, F, Q);
    for (int i = 0; i < 4; i++) Q[i] += m->ext[i];
    Q[0] += m->weight;
    const double gyro = m->Ip * m->speed_ratio;
    Q[2] -= gyro * y[7];
    Q[3] += gyro * y[6];
    for (int i = 0; i < 4; i++) {
        f[i] = y[4 + i];
        f[4 + i] = Q[i];
    }
    f[8] = m->speed_ratio;
    return GBROM_OK;
}

/* Column of state index for position j of ψ̄ beyond the edge block (film, then mid-plane coordinates). */
static int group_column(const group_t *g, int j) { return j < g->r ? g->film_off + j : g->gamma_off + j - g->r; }

/* Film, mid-plane rows and force derivatives of one group (HyperReducedModel.jacobian, loop body). */
static void group_jacobian(gbrom_model *m, group_t *g, double *J) {
    const int n = m->n_state, nb = g->nb, r = g->r, mf = g->m_fv, np_ = g->npairs;
    const int sv = g->s[FAM_V], su = g->s[FAM_U], sw = g->s[FAM_W], sg = g->s[FAM_G], sf = g->s[FAM_FV];
    /* d(edge)/dq = P_edge (PᵀU_fv)⁺ d f_v,s/dq   (m_fv x 4) */
    for (int i = 0; i < mf; i++)
        for (int q = 0; q < 4; q++) {
            double acc = 0.0;
            for (int s = 0; s < sf; s++) acc += g->edge[i * sf + s] * g->dval[FAM_FV][4 * s + q];
            g->de_dq[4 * i + q] = m->pe * acc;
        }
    for (int a = 0; a < r; a++) {
        double *row = J + (size_t)(g->film_off + a) * n;
        /* one pass over G_r[a]: Gv = Σ_s v_s G[a,s,:] (pair weights) and qp[s] = G[a,s,:]·pairs */
        const double *Qa = g->quad + (size_t)a * sv * np_;
        memset(g->Gv, 0, sizeof(double) * np_);
        for (int s = 0; s < sv; s++) {
            const double *Qs = Qa + (size_t)s * np_;
            const double vs = g->val[FAM_V][s];
            g->qp[s] = dot(Qs, g->pairs, np_);
            for (int p = 0; p < np_; p++) g->Gv[p] += Qs[p] * vs;
        }
        /* ∂/∂ψ̄_i of Σ_p Gv_p ψ̄_i ψ̄_j: the diagonal pairs count twice */
        memset(g->Msp, 0, sizeof(double) * nb);
        int p = 0;
        for (int i = 0; i < nb; i++) {
            g->Msp[i] += 2.0 * g->Gv[p] * g->pb[i];
            p++;
            for (int j = i + 1; j < nb; j++, p++) {
                g->Msp[i] += g->Gv[p] * g->pb[j];
                g->Msp[j] += g->Gv[p] * g->pb[i];
            }
        }
        const double *CSa = g->cs + (size_t)a * su * nb;
        for (int s = 0; s < su; s++) g->cu[s] = dot(CSa + (size_t)s * nb, g->pb, nb);
        for (int j = 0; j < nb; j++) {
            double Fu = 0.0;
            for (int s = 0; s < su; s++) Fu += CSa[(size_t)s * nb + j] * g->val[FAM_U][s];
            g->Jpsi[j] = -m->couette * g->linear[(size_t)a * nb + j] + m->cs * Fu + g->Msp[j];
        }
        for (int q = 0; q < 4; q++) {
            double ju = 0.0, jv = 0.0, je = 0.0;
            for (int s = 0; s < su; s++) ju += g->cu[s] * g->dval[FAM_U][4 * s + q];
            for (int s = 0; s < sv; s++) jv += g->qp[s] * g->dval[FAM_V][4 * s + q];
            for (int i = 0; i < mf; i++) je += g->Jpsi[i] * g->de_dq[4 * i + q];
            row[q] = m->cs * ju + jv + je;
        }
        for (int j = mf; j < nb; j++) row[group_column(g, j - mf)] = g->Jpsi[j];
    }
    for (int a = 0; a < g->rg; a++) {
        double *row = J + (size_t)(g->gamma_off + a) * n;
        const double *Ka = g->iface + (size_t)a * sw * nb;
        for (int s = 0; s < sw; s++) g->ck[s] = dot(Ka + (size_t)s * nb, g->pb, nb) - m->cs * g->isrc[a * sw + s];
        for (int j = 0; j < nb; j++) {
            double acc = 0.0;
            for (int s = 0; s < sw; s++) acc += Ka[(size_t)s * nb + j] * g->val[FAM_W][s];
            g->Kw[j] = acc;
        }
        for (int q = 0; q < 4; q++) {
            double kq = 0.0, ke = 0.0;
            for (int s = 0; s < sw; s++) kq += g->ck[s] * g->dval[FAM_W][4 * s + q];
            for (int i = 0; i < mf; i++) ke += g->Kw[i] * g->de_dq[4 * i + q];
            row[q] = kq + ke;
        }
        for (int j = mf; j < nb; j++) row[group_column(g, j - mf)] = g->Kw[j];
    }
    for (int fr = 0; fr < 2 * g->n_bearings; fr++) {
        double *drow = m->dF + (size_t)g->force_rows[fr] * n;
        const double *Fo = g->force + (size_t)fr * sg * nb;
        for (int j = 0; j < nb; j++) {
            double acc = 0.0;
            for (int s = 0; s < sg; s++) acc += Fo[(size_t)s * nb + j] * g->val[FAM_G][s];
            g->Qg[j] = acc;
        }
        for (int s = 0; s < sg; s++) g->cf[s] = dot(Fo + (size_t)s * nb, g->pb, nb);
        for (int q = 0; q < 4; q++) {
            double qq = 0.0, qe = 0.0;
            for (int s = 0; s < sg; s++) qq += g->cf[s] * g->dval[FAM_G][4 * s + q];
            for (int i = 0; i < mf; i++) qe += g->Qg[i] * g->de_dq[4 * i + q];
            drow[q] += qq + qe;
        }
        for (int j = mf; j < nb; j++) drow[group_column(g, j - mf)] += g->Qg[j];
    }
}

int gbrom_jacobian(gbrom_model *m, const double *y, double *J) {
    int st = sample_coefficients(m, y, 1);
    if (st != GBROM_OK) return st;
    const int n = m->n_state;
    memset(J, 0, sizeof(double) * (size_t)n * n);
    memset(m->dF, 0, sizeof(double) * 4 * (size_t)n);
    for (int k = 0; k < m->n_groups; k++) {
        group_t *g = &m->group[k];
        group_values(m, g, 1);
        group_psi_bar(m, g, y);
        group_jacobian(m, g, J);
    }
    /* rotor rows: T dF, gyroscopic coupling, imbalance phase, and q' = v */
    for (int i = 0; i < 4; i++) {
        double *row = J + (size_t)(4 + i) * n;
        for (int c = 0; c < n; c++)
            row[c] = m->E[0][i] * m->dF[c] + m->E[1][i] * m->dF[n + c] + m->E[2][i] * m->dF[2 * n + c]
                     + m->E[3][i] * m->dF[3 * n + c];
    }
    const double gyro = m->Ip * m->speed_ratio;
    J[(size_t)6 * n + 7] += -gyro;
    J[(size_t)7 * n + 6] += gyro;
    double imb[4], dimb[4], dQ[4];
    imbalance_forces(m, y[8], imb, dimb);
    generalized(m, dimb, dQ);
    for (int i = 0; i < 4; i++) {
        J[(size_t)(4 + i) * n + 8] += dQ[i];
        J[(size_t)i * n + 4 + i] = 1.0;
    }
    return GBROM_OK;
}

/* ------------------------------------------------------------------------------------------------ outputs */
int gbrom_outputs(gbrom_model *m, const double *y, double *force, double *eccentricity, double *min_film) {
    if (!m->has_inputs) return GBROM_BAD_INPUT;
    double ecc[4];
    eccentricities(m, y, ecc);
    if (eccentricity)
        for (int i = 0; i < 4; i++) eccentricity[i] = ecc[i];
    if (min_film)
        for (int b = 0; b < 2; b++)
            min_film[b] = (1.0 - m->growth - hypot(ecc[2 * b], ecc[2 * b + 1])) * m->par[P_CLEARANCE];
    if (!force) return GBROM_OK;
    /* forces need only f_v and g = 1/f_v at the sampled nodes: closed form, no coefficient functions */
    const double a_depth = m->par[P_ALPHA] * m->par[P_DEPTH];
    for (int i = 0; i < m->n_nodes; i++) {
        int b = (int)m->node_bearing[i];
        double H = 1.0 - m->growth - ecc[2 * b] * m->node_cos[i] - ecc[2 * b + 1] * m->node_sin[i];
        if (!(H > MIN_TRIAL_FILM)) return GBROM_REJECTED;
        m->fv[i] = H + a_depth;
        m->g[i] = 1.0 / m->fv[i];
    }
    double forces[4] = {0, 0, 0, 0};
    for (int k = 0; k < m->n_groups; k++) {
        group_t *g = &m->group[k];
        for (int j = 0; j < g->s[FAM_FV]; j++) g->val[FAM_FV][j] = m->fv[g->fam_pos[FAM_FV][j]];
        for (int j = 0; j < g->s[FAM_G]; j++) g->val[FAM_G][j] = m->g[g->fam_pos[FAM_G][j]];
        group_psi_bar(m, g, y);
        const int nb = g->nb, sg = g->s[FAM_G];
        for (int r = 0; r < 2 * g->n_bearings; r++) {
            const double *Fo = g->force + (size_t)r * sg * nb;
            double acc = 0.0;
            for (int s = 0; s < sg; s++) acc += dot(Fo + (size_t)s * nb, g->pb, nb) * g->val[FAM_G][s];
            forces[g->force_rows[r]] += acc;
        }
    }
    for (int i = 0; i < 4; i++) force[i] = forces[i] * m->force_scale;
    return GBROM_OK;
}

int gbrom_min_film_ratio(const gbrom_model *m, const double *y, double *ratio, int *bearing) {
    if (!m->has_inputs) return GBROM_BAD_INPUT;
    double ecc[4];
    eccentricities(m, y, ecc);
    double h1 = 1.0 - m->growth - hypot(ecc[0], ecc[1]);
    double h2 = 1.0 - m->growth - hypot(ecc[2], ecc[3]);
    *ratio = h2 < h1 ? h2 : h1;
    if (bearing) *bearing = h2 < h1 ? 2 : 1;
    return GBROM_OK;
}
