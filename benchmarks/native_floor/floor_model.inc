/* The native plumbing floor: included by floor_plant.c and floor_controller.c, a model with
 * the interface of WAcrobotPlant or WAcrobotController whose doStep does nothing. Timing our master on two of them measures what fmpy's
 * ctypes calls and the FMI layer cost per step, independent of any model. */
static WacStatus floor_initialize(WacInstance *inst)
{
    (void)inst;
    return WAC_OK;
}

static WacStatus floor_do_step(WacInstance *inst, double t, double h)
{
    (void)inst;
    (void)t;
    (void)h;
    return WAC_OK;
}

const WacModel wac_model = {
    .model_identifier = FLOOR_IDENTIFIER,
    .guid = WAC_GUID,
    .variables = wac_variables,
    .n_variables = WAC_N_VARIABLES,
    .data_size = 0,
    .has_cs = 1,
    .has_me = 0,
    .initialize = floor_initialize,
    .do_step = floor_do_step,
};
