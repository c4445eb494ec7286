/* model.c of the benchmark's do-nothing FMUs (see config.h): every call checked by the shared layer as
 * for the real FMUs, no equations; doStep only counts. */
#include "model.h"

void model_reset(ModelInstance *m) { m->data.h.steps = 0; }

void model_calculate_initial(ModelInstance *m) { (void)m; }

Status model_exit_initialization(ModelInstance *m)
{
    (void)m;
    return OK;
}

Status model_do_step(ModelInstance *m, double h)
{
    (void)h;
    m->data.h.steps++;
    return OK;
}

int model_validate_hidden(const ModelData *d) { return d->h.steps >= 0; }
