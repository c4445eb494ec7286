/* model.c of the benchmark's do-nothing FMUs (see config.h): every call checked by the shared layer as
 * for the real FMUs, no equations; doStep only counts.  Every Float64 output is 1 (a positive altitude
 * and speed, so that the master's health checks let the run go on). */
#include "model.h"

void model_reset(ModelInstance *m) { m->data.h.steps = 0; }

void model_calculate_initial(ModelInstance *m)
{
    for (uint32_t vr = 0; vr < (uint32_t)model_variable_count(); vr++) {
        const VariableInfo *info = model_variable(vr);
        if (info->causality == CausalityOutput && info->type == TypeFloat64)
            *(double *)((char *)&m->data.v + info->offset) = 1.0;
    }
}

Status model_exit_initialization(ModelInstance *m)
{
    model_calculate_initial(m);
    return OK;
}

Status model_do_step(ModelInstance *m, double h)
{
    (void)h;
    m->data.h.steps++;
    return OK;
}

int model_validate_hidden(const ModelData *d) { return d->h.steps >= 0; }
