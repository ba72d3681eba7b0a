/* A minimal FMI 2.0 / 3.0 co-simulation host in C, as any non-Python importer is: it loads the
 * FMUs' binaries (dlopen on Linux, LoadLibrary on Windows: the same source is cross-compiled
 * with mingw-w64 and run under Wine), sets start values, closes the loop with a fixed-step
 * Gauss-Seidel scheme (the FMUs in file order; before each doStep, the connections into that
 * FMU are applied), prints the recorded values at the end and frees everything. Exit code 0
 * only if every call returned OK (or Warning).
 *
 * FMI 2.0 and FMI 3.0 FMUs (co-simulation) alike, in one loop.
 *
 * Usage: wacrobot_host CONFIG           close the loop
 *        wacrobot_host --misuse CONFIG  call the first FMU out of order, with a wrong GUID,
 *                                       NULL arguments and absurd steps;
 *                                       print "<label> <status>" per call (exit 0)
 * CONFIG lines (whitespace separated; no spaces inside a path):
 *   fmu <binary path> <model identifier> <guid> <resource uri>           (FMI 2.0)
 *   fmu3 <binary path> <model identifier> <token> <resource folder path/> (FMI 3.0)
 *   start <fmu index> <R|I|B> <value reference> <value>
 *   connect <from fmu> <from vr> <to fmu> <to vr>          (Reals)
 *   record <fmu index> <value reference> <label>
 *   experiment <start time> <stop time> <step>
 *   trajectory <csv path>     (optional: time and the recorded values at every point)
 * Built by tests/test_native_c_host.py (system compiler) and tests/test_native_wine_host.py
 * (x86_64-w64-mingw32-gcc) against fmpy's FMI headers.
 */
#ifdef _WIN32
/* mingw-w64's own C99 printf/scanf (not msvcrt's): "%.17g" and "%lf" round-trip doubles. */
#define __USE_MINGW_ANSI_STDIO 1
#include <windows.h>
typedef HMODULE Library;
#define LIBRARY_OPEN(path) LoadLibraryA(path)
#define LIBRARY_SYMBOL(lib, name) ((void *)GetProcAddress((lib), (name)))
#define LIBRARY_CLOSE(lib) FreeLibrary(lib)
#else
#include <dlfcn.h>
typedef void *Library;
#define LIBRARY_OPEN(path) dlopen((path), RTLD_NOW | RTLD_LOCAL)
#define LIBRARY_SYMBOL(lib, name) dlsym((lib), (name))
#define LIBRARY_CLOSE(lib) dlclose(lib)
#endif
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmi3Functions.h"

#define MAX_FMUS 8
#define MAX_ITEMS 256

/* One loaded FMU of either FMI version; the fmu_* functions below hide the difference. */
typedef struct {
    int version;                     /* 2 or 3 */
    Library lib;
    char model[128], guid[128], location[1024];   /* location: FMI 2.0 URI, FMI 3.0 path */
    void *c;
    fmi2InstantiateTYPE *instantiate2;
    fmi2FreeInstanceTYPE *free2;
    fmi2SetupExperimentTYPE *setup2;
    fmi2EnterInitializationModeTYPE *enter_init2;
    fmi2ExitInitializationModeTYPE *exit_init2;
    fmi2TerminateTYPE *terminate2;
    fmi2SetRealTYPE *set_real2;
    fmi2GetRealTYPE *get_real2;
    fmi2SetIntegerTYPE *set_integer2;
    fmi2SetBooleanTYPE *set_boolean2;
    fmi2DoStepTYPE *do_step2;
    fmi3InstantiateCoSimulationTYPE *instantiate3;
    fmi3FreeInstanceTYPE *free3;
    fmi3EnterInitializationModeTYPE *enter_init3;
    fmi3ExitInitializationModeTYPE *exit_init3;
    fmi3TerminateTYPE *terminate3;
    fmi3SetFloat64TYPE *set_float64;
    fmi3GetFloat64TYPE *get_float64;
    fmi3SetInt32TYPE *set_int32;
    fmi3SetBooleanTYPE *set_boolean3;
    fmi3DoStepTYPE *do_step3;
} Fmu;

typedef struct { int fmu; char type; unsigned vr; double value; } Start;
typedef struct { int from, to; unsigned from_vr, to_vr; } Connection;
typedef struct { int fmu; unsigned vr; char label[64]; } Record;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    (void)env;
    va_list args;
    va_start(args, message);
    fprintf(stderr, "[%d] %s (%s): ", (int)status, name, category);
    vfprintf(stderr, message, args);
    fputc('\n', stderr);
    va_end(args);
}

/* FMI 3.0 passes the instance environment, not the name: ours is the model identifier. */
static void logger3(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                    fmi3String message)
{
    fprintf(stderr, "[%d] %s (%s): %s\n", (int)status, (const char *)env, category, message);
}

static fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static void *symbol(Fmu *f, const char *name)
{
    void *s = LIBRARY_SYMBOL(f->lib, name);
    if (!s) {
        fprintf(stderr, "host: %s has no %s\n", f->model, name);
        exit(3);
    }
    return s;
}

static void bind_functions(Fmu *f)
{
    if (f->version == 2) {
        f->instantiate2 = symbol(f, "fmi2Instantiate");
        f->free2 = symbol(f, "fmi2FreeInstance");
        f->setup2 = symbol(f, "fmi2SetupExperiment");
        f->enter_init2 = symbol(f, "fmi2EnterInitializationMode");
        f->exit_init2 = symbol(f, "fmi2ExitInitializationMode");
        f->terminate2 = symbol(f, "fmi2Terminate");
        f->set_real2 = symbol(f, "fmi2SetReal");
        f->get_real2 = symbol(f, "fmi2GetReal");
        f->set_integer2 = symbol(f, "fmi2SetInteger");
        f->set_boolean2 = symbol(f, "fmi2SetBoolean");
        f->do_step2 = symbol(f, "fmi2DoStep");
    } else {
        f->instantiate3 = symbol(f, "fmi3InstantiateCoSimulation");
        f->free3 = symbol(f, "fmi3FreeInstance");
        f->enter_init3 = symbol(f, "fmi3EnterInitializationMode");
        f->exit_init3 = symbol(f, "fmi3ExitInitializationMode");
        f->terminate3 = symbol(f, "fmi3Terminate");
        f->set_float64 = symbol(f, "fmi3SetFloat64");
        f->get_float64 = symbol(f, "fmi3GetFloat64");
        f->set_int32 = symbol(f, "fmi3SetInt32");
        f->set_boolean3 = symbol(f, "fmi3SetBoolean");
        f->do_step3 = symbol(f, "fmi3DoStep");
    }
}

/* A co-simulation instance with the GUID / instantiation token ``token``, logging to stderr
 * (or, ``with_logger`` 0, with NULL callbacks / a NULL logMessage). */
static void *fmu_instantiate(Fmu *f, const char *token, int with_logger)
{
    if (f->version == 2)
        return f->instantiate2(f->model, fmi2CoSimulation, token, f->location,
                               with_logger ? &callbacks : NULL, fmi2False, fmi2False);
    return f->instantiate3(f->model, token, f->location, fmi3False, fmi3False, fmi3False,
                           fmi3False, NULL, 0, f->model, with_logger ? logger3 : NULL, NULL);
}

static void fmu_free(Fmu *f, void *c)
{
    if (f->version == 2)
        f->free2(c);
    else
        f->free3(c);
}

/* FMI 2.0: fmi2SetupExperiment; FMI 3.0 has none (the experiment comes with Enter...). */
static int fmu_setup(Fmu *f, void *c, double t0, double t_stop)
{
    return f->version == 2 ? (int)f->setup2(c, fmi2False, 0.0, t0, fmi2True, t_stop) : 0;
}

static int fmu_enter_init(Fmu *f, void *c, double t0, double t_stop)
{
    return f->version == 2 ? (int)f->enter_init2(c)
                           : (int)f->enter_init3(c, fmi3False, 0.0, t0, fmi3True, t_stop);
}

static int fmu_exit_init(Fmu *f, void *c)
{
    return f->version == 2 ? (int)f->exit_init2(c) : (int)f->exit_init3(c);
}

static int fmu_terminate(Fmu *f, void *c)
{
    return f->version == 2 ? (int)f->terminate2(c) : (int)f->terminate3(c);
}

static int fmu_set_real(Fmu *f, void *c, unsigned vr, double v)
{
    const fmi2ValueReference r = vr;
    return f->version == 2 ? (int)f->set_real2(c, &r, 1, &v)
                           : (int)f->set_float64(c, &r, 1, &v, 1);
}

static int fmu_get_real(Fmu *f, void *c, unsigned vr, double *v)
{
    const fmi2ValueReference r = vr;
    return f->version == 2 ? (int)f->get_real2(c, &r, 1, v)
                           : (int)f->get_float64(c, &r, 1, v, 1);
}

static int fmu_set_integer(Fmu *f, void *c, unsigned vr, int v)
{
    const fmi2ValueReference r = vr;
    const fmi3Int32 v3 = v;
    return f->version == 2 ? (int)f->set_integer2(c, &r, 1, &v)
                           : (int)f->set_int32(c, &r, 1, &v3, 1);
}

static int fmu_set_boolean(Fmu *f, void *c, unsigned vr, int v)
{
    const fmi2ValueReference r = vr;
    const fmi3Boolean v3 = v != 0;
    return f->version == 2 ? (int)f->set_boolean2(c, &r, 1, &v)
                           : (int)f->set_boolean3(c, &r, 1, &v3, 1);
}

static int fmu_do_step(Fmu *f, void *c, double t, double h)
{
    if (f->version == 2)
        return (int)f->do_step2(c, t, h, fmi2True);
    fmi3Boolean event = fmi3False, terminate = fmi3False, early = fmi3False;
    fmi3Float64 last = t;
    return (int)f->do_step3(c, t, h, fmi3True, &event, &terminate, &early, &last);
}

static const char *load_error(void)
{
#ifdef _WIN32
    static char text[64];
    snprintf(text, sizeof text, "LoadLibrary error %lu", (unsigned long)GetLastError());
    return text;
#else
    return dlerror();
#endif
}

/* Is any Python runtime mapped into this process? (It must not be: native FMUs only.) */
static int python_mapped(void)
{
    int python = 0;
#ifdef _WIN32
    typedef BOOL(WINAPI * EnumModules)(HANDLE, HMODULE *, DWORD, LPDWORD);
    EnumModules enum_modules = (EnumModules)(void (*)(void))GetProcAddress(
        GetModuleHandleA("kernel32.dll"), "K32EnumProcessModules");
    HMODULE modules[512];
    DWORD bytes = 0;
    if (enum_modules && enum_modules(GetCurrentProcess(), modules, sizeof modules, &bytes)) {
        for (DWORD k = 0; k < bytes / sizeof(HMODULE) && k < 512; k++) {
            char name[MAX_PATH];
            if (GetModuleFileNameA(modules[k], name, sizeof name))
                python = python || strstr(name, "python") != NULL;
        }
    }
#else
    char line[2048];
    FILE *maps = fopen("/proc/self/maps", "r");
    while (maps && fgets(line, sizeof line, maps))
        python = python || strstr(line, "libpython") != NULL;
    if (maps)
        fclose(maps);
#endif
    return python;
}

/* Statuses are compared as ints: OK 0, Warning 1, Discard 2, Error 3, Fatal 4 in both. */
static int check(int s, const char *what, const Fmu *f)
{
    if (s > 1) {
        fprintf(stderr, "host: %s of %s returned status %d\n", what, f->model, s);
        return 0;
    }
    return 1;
}

/* Out-of-order calls and a wrong GUID / token on the first FMU: one "<label> <status>" line
 * each (an instance that is not created prints 0, a created one 1). Every result goes to
 * stdout; the FMU's log messages to stderr. */
static int misuse(Fmu *f, double t0, double t_stop, double h)
{
    void *bad = fmu_instantiate(f, "{00000000-0000-0000-0000-000000000000}", 1);
    printf("instantiate_wrong_guid %d\n", bad != NULL);
    if (bad)
        fmu_free(f, bad);
    bad = fmu_instantiate(f, NULL, 1);
    printf("instantiate_null_guid %d\n", bad != NULL);
    if (bad)
        fmu_free(f, bad);
    bad = fmu_instantiate(f, f->guid, 0);
    printf("instantiate_without_callbacks %d\n", bad != NULL);
    if (bad)
        fmu_free(f, bad);
    void *c = fmu_instantiate(f, f->guid, 1);
    printf("instantiate %d\n", c != NULL);
    if (!c)
        return 1;
    double v = 0.0;
    printf("do_step_before_initialization %d\n", fmu_do_step(f, c, t0, h));
    printf("exit_initialization_before_enter %d\n", fmu_exit_init(f, c));
    printf("setup %d\n", fmu_setup(f, c, t0, t_stop));
    printf("enter_initialization %d\n", fmu_enter_init(f, c, t0, t_stop));
    printf("enter_initialization_twice %d\n", fmu_enter_init(f, c, t0, t_stop));
    printf("get_real_unknown_reference %d\n", fmu_get_real(f, c, 99999, &v));
    printf("get_real_null_values %d\n", fmu_get_real(f, c, 0, NULL));   /* vr 0: a Real */
    printf("exit_initialization %d\n", fmu_exit_init(f, c));
    if (f->version == 2)
        printf("setup_after_initialization %d\n", fmu_setup(f, c, t0, t_stop));
    printf("do_step %d\n", fmu_do_step(f, c, t0, h));
    printf("do_step_negative_step %d\n", fmu_do_step(f, c, t0 + h, -h));
    printf("do_step_nan_step %d\n", fmu_do_step(f, c, t0 + h, strtod("nan", NULL)));
    printf("do_step_huge_step %d\n", fmu_do_step(f, c, t0 + h, 1e9));
    printf("do_step_null_instance %d\n", fmu_do_step(f, NULL, t0 + h, h));
    fmu_free(f, NULL);
    printf("free_null_instance 1\n");   /* reached: freeing NULL does nothing */
    printf("terminate %d\n", fmu_terminate(f, c));
    printf("do_step_after_terminate %d\n", fmu_do_step(f, c, t0 + h, h));
    printf("terminate_twice %d\n", fmu_terminate(f, c));
    fmu_free(f, c);
    return 0;
}

int main(int argc, char **argv)
{
    static Fmu fmus[MAX_FMUS];
    static Start starts[MAX_ITEMS];
    static Connection conns[MAX_ITEMS];
    static Record records[MAX_ITEMS];
    int n_fmus = 0, n_starts = 0, n_conns = 0, n_records = 0, ok = 1;
    double t0 = 0.0, t_stop = 0.0, h = 0.0;
    char line[2048], kind[32], trajectory[1024] = "";
    const int misuse_mode = argc == 3 && !strcmp(argv[1], "--misuse");
    if (argc != 2 && !misuse_mode) {
        fprintf(stderr, "usage: %s [--misuse] CONFIG\n", argv[0]);
        return 2;
    }
    FILE *cfg = fopen(argv[argc - 1], "r");
    if (!cfg) {
        perror(argv[argc - 1]);
        return 2;
    }
    while (fgets(line, sizeof line, cfg)) {
        if (sscanf(line, "%31s", kind) != 1)
            continue;
        if ((!strcmp(kind, "fmu") || !strcmp(kind, "fmu3")) && n_fmus < MAX_FMUS) {
            Fmu *f = &fmus[n_fmus++];
            char path[1024];
            f->version = kind[3] == '3' ? 3 : 2;
            if (sscanf(line, "%*s %1023s %127s %127s %1023s", path, f->model, f->guid,
                       f->location) != 4)
                return 2;
            f->lib = LIBRARY_OPEN(path);
            if (!f->lib) {
                fprintf(stderr, "host: loading %s failed: %s\n", path, load_error());
                return 4;
            }
            bind_functions(f);
        } else if (!strcmp(kind, "start") && n_starts < MAX_ITEMS) {
            Start *s = &starts[n_starts++];
            if (sscanf(line, "start %d %c %u %lf", &s->fmu, &s->type, &s->vr, &s->value) != 4)
                return 2;
        } else if (!strcmp(kind, "connect") && n_conns < MAX_ITEMS) {
            Connection *c = &conns[n_conns++];
            if (sscanf(line, "connect %d %u %d %u", &c->from, &c->from_vr, &c->to,
                       &c->to_vr) != 4)
                return 2;
        } else if (!strcmp(kind, "record") && n_records < MAX_ITEMS) {
            Record *r = &records[n_records++];
            if (sscanf(line, "record %d %u %63s", &r->fmu, &r->vr, r->label) != 3)
                return 2;
        } else if (!strcmp(kind, "experiment")) {
            if (sscanf(line, "experiment %lf %lf %lf", &t0, &t_stop, &h) != 3)
                return 2;
        } else if (!strcmp(kind, "trajectory")) {
            if (sscanf(line, "trajectory %1023s", trajectory) != 1)
                return 2;
        }
    }
    fclose(cfg);
    if (!n_fmus || !(h > 0.0))
        return 2;
    if (misuse_mode) {
        const int rc = misuse(&fmus[0], t0, t_stop, h);
        for (int i = 0; i < n_fmus; i++)
            LIBRARY_CLOSE(fmus[i].lib);
        return rc;
    }

    for (int i = 0; i < n_fmus && ok; i++) {
        Fmu *f = &fmus[i];
        f->c = fmu_instantiate(f, f->guid, 1);
        if (!f->c) {
            fprintf(stderr, "host: instantiating %s failed\n", f->model);
            ok = 0;
            break;
        }
        ok = check(fmu_setup(f, f->c, t0, t_stop), "setup", f)
             && check(fmu_enter_init(f, f->c, t0, t_stop), "enterInitializationMode", f);
    }
    for (int k = 0; k < n_starts && ok; k++) {
        Start *s = &starts[k];
        Fmu *f = &fmus[s->fmu];
        const int st = s->type == 'R' ? fmu_set_real(f, f->c, s->vr, s->value)
                       : s->type == 'I' ? fmu_set_integer(f, f->c, s->vr, (int)s->value)
                                        : fmu_set_boolean(f, f->c, s->vr, (int)s->value);
        ok = check(st, "start value", f);
    }
    for (int i = 0; i < n_fmus && ok; i++)
        ok = check(fmu_exit_init(&fmus[i], fmus[i].c), "exitInitializationMode", &fmus[i]);

    FILE *csv = NULL;
    if (ok && trajectory[0]) {
        csv = fopen(trajectory, "w");
        if (!csv) {
            perror(trajectory);
            ok = 0;
        } else {
            fprintf(csv, "time");
            for (int k = 0; k < n_records; k++)
                fprintf(csv, ",%s", records[k].label);
            fputc('\n', csv);
        }
    }
    const long n_steps = (long)((t_stop - t0) / h + 0.5);
    for (long step = 0; step <= n_steps && ok; step++) {
        const double t = t0 + step * h;
        if (csv) {   /* the communication point t, before the step from it */
            fprintf(csv, "%.17g", t);
            for (int k = 0; k < n_records && ok; k++) {
                double v = 0.0;
                Fmu *f = &fmus[records[k].fmu];
                ok = check(fmu_get_real(f, f->c, records[k].vr, &v), "getReal", f);
                fprintf(csv, ",%.17g", v);
            }
            fputc('\n', csv);
        }
        if (step == n_steps)
            break;
        for (int i = 0; i < n_fmus && ok; i++) {
            for (int k = 0; k < n_conns && ok; k++) {
                if (conns[k].to != i)
                    continue;
                double v = 0.0;
                Fmu *src = &fmus[conns[k].from];
                ok = check(fmu_get_real(src, src->c, conns[k].from_vr, &v), "getReal", src)
                     && check(fmu_set_real(&fmus[i], fmus[i].c, conns[k].to_vr, v), "setReal",
                              &fmus[i]);
            }
            if (ok)
                ok = check(fmu_do_step(&fmus[i], fmus[i].c, t, h), "doStep", &fmus[i]);
        }
    }
    if (csv && fclose(csv) != 0)
        ok = 0;
    for (int k = 0; k < n_records && ok; k++) {
        double v = 0.0;
        Fmu *f = &fmus[records[k].fmu];
        ok = check(fmu_get_real(f, f->c, records[k].vr, &v), "getReal", f);
        if (ok)
            printf("%s %.17g\n", records[k].label, v);
    }
    printf("libpython_mapped %d\n", python_mapped());
    for (int i = 0; i < n_fmus; i++) {
        if (fmus[i].c) {
            if (ok)
                check(fmu_terminate(&fmus[i], fmus[i].c), "terminate", &fmus[i]);
            fmu_free(&fmus[i], fmus[i].c);
        }
        if (fmus[i].lib)
            LIBRARY_CLOSE(fmus[i].lib);
    }
    return ok ? 0 : 1;
}
