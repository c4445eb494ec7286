/*
 * model.c of the toy FMU: y' = (u - y)/tau, y(0) = 0, integrated exactly over each communication step
 * with u held constant: y(t + h) = y(t) + (u - y(t)) (1 - exp(-h/tau)).
 */
#include <math.h>

#include "model.h"

void model_reset(ModelInstance *m)
{
    m->data.h.x = 0.0;
    m->data.h.steps = 0;
}

void model_calculate_initial(ModelInstance *m)
{
    ModelVariables *v = &m->data.v;
    v->y = m->data.h.x;
    v->y_gain = v->gain * v->y;
}

Status model_exit_initialization(ModelInstance *m)
{
    ModelVariables *v = &m->data.v;
    if (!(isfinite(v->tau) && v->tau > 0.0)) {
        model_error(m, "tau = %g s: the time constant must be finite and > 0", v->tau);
        return Error;
    }
    if (!isfinite(v->gain)) {
        model_error(m, "gain = %g is not a finite number", v->gain);
        return Error;
    }
    if (v->n < 0) {
        model_error(m, "n = %d must be >= 0", (int)v->n);
        return Error;
    }
    model_calculate_initial(m);
    return OK;
}

Status model_do_step(ModelInstance *m, double h)
{
    ModelVariables *v = &m->data.v;
    ModelHidden *s = &m->data.h;
    ModelScratch *c = &m->scratch;
    if (!isfinite(v->gain)) { /* tunable: may have been set in Step Mode */
        model_error(m, "gain = %g is not a finite number", v->gain);
        return Error;
    }
    if (h != c->h || v->tau != c->tau) {
        c->h = h;
        c->tau = v->tau;
        c->a = -expm1(-h / v->tau);
    }
    s->x += (v->u - s->x) * c->a;
    s->steps++;
    v->y = s->x;
    v->y_gain = v->gain * s->x;
    if (m->logging_on && v->n > 0 && s->steps % v->n == 0)
        model_log(m, OK, "logEvents", "%s: step %lld, t = %.17g s, y = %.17g", v->label, (long long)s->steps,
                  m->time + h, v->y);
    return OK;
}

/* The toy indexes nothing; a usable filter state is finite and the step count not negative. */
int model_validate_hidden(const ModelData *d) { return isfinite(d->h.x) && d->h.steps >= 0; }
