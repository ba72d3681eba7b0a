/* A minimal FMI 2.0 co-simulation host in C, as any non-Python importer is: it loads the
 * FMUs' binaries (dlopen on Linux, LoadLibrary on Windows: the same source is cross-compiled
 * with mingw-w64 and run under Wine), sets start values, closes the loop with a fixed-step
 * Gauss-Seidel scheme (the FMUs in file order; before each doStep, the connections into that
 * FMU are applied), prints the recorded values at the end and frees everything. Exit code 0
 * only if every call returned fmi2OK (or fmi2Warning).
 *
 * Usage: wacrobot_host CONFIG           close the loop
 *        wacrobot_host --misuse CONFIG  call the first FMU out of order and with a wrong GUID;
 *                                       print "<label> <status>" per call (exit 0)
 * CONFIG lines (whitespace separated; no spaces inside a path):
 *   fmu <binary path> <model identifier> <guid> <resource uri>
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

#define MAX_FMUS 8
#define MAX_ITEMS 256

typedef struct {
    Library lib;
    char model[128], guid[128], uri[1024];
    fmi2Component c;
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter_init;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2TerminateTYPE *terminate;
    fmi2SetRealTYPE *set_real;
    fmi2GetRealTYPE *get_real;
    fmi2SetIntegerTYPE *set_integer;
    fmi2SetBooleanTYPE *set_boolean;
    fmi2DoStepTYPE *do_step;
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

static void *symbol(Fmu *f, const char *name)
{
    void *s = LIBRARY_SYMBOL(f->lib, name);
    if (!s) {
        fprintf(stderr, "host: %s has no %s\n", f->model, name);
        exit(3);
    }
    return s;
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

static int check(fmi2Status s, const char *what, const Fmu *f)
{
    if (s > fmi2Warning) {
        fprintf(stderr, "host: %s of %s returned status %d\n", what, f->model, (int)s);
        return 0;
    }
    return 1;
}

/* Out-of-order calls and a wrong GUID on the first FMU: one "<label> <status>" line each (an
 * instance that is not created prints 0, a created one 1). Every result goes to stdout; the
 * FMU's log messages to stderr. */
static int misuse(Fmu *f, double t0, double t_stop, double h)
{
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component bad = f->instantiate(f->model, fmi2CoSimulation,
                                       "{00000000-0000-0000-0000-000000000000}", f->uri,
                                       &callbacks, fmi2False, fmi2False);
    printf("instantiate_wrong_guid %d\n", bad != NULL);
    if (bad)
        f->free_instance(bad);
    bad = f->instantiate(f->model, fmi2CoSimulation, f->guid, f->uri, NULL, fmi2False,
                         fmi2False);
    printf("instantiate_without_callbacks %d\n", bad != NULL);
    fmi2Component c = f->instantiate(f->model, fmi2CoSimulation, f->guid, f->uri, &callbacks,
                                     fmi2False, fmi2False);
    printf("instantiate %d\n", c != NULL);
    if (!c)
        return 1;
    double v = 0.0;
    const fmi2ValueReference unknown_vr = 99999;
    printf("do_step_before_initialization %d\n", (int)f->do_step(c, t0, h, fmi2True));
    printf("exit_initialization_before_enter %d\n", (int)f->exit_init(c));
    printf("setup %d\n", (int)f->setup(c, fmi2False, 0.0, t0, fmi2True, t_stop));
    printf("enter_initialization %d\n", (int)f->enter_init(c));
    printf("enter_initialization_twice %d\n", (int)f->enter_init(c));
    printf("get_real_unknown_reference %d\n", (int)f->get_real(c, &unknown_vr, 1, &v));
    printf("exit_initialization %d\n", (int)f->exit_init(c));
    printf("setup_after_initialization %d\n",
           (int)f->setup(c, fmi2False, 0.0, t0, fmi2True, t_stop));
    printf("do_step %d\n", (int)f->do_step(c, t0, h, fmi2True));
    printf("do_step_negative_step %d\n", (int)f->do_step(c, t0 + h, -h, fmi2True));
    printf("terminate %d\n", (int)f->terminate(c));
    printf("do_step_after_terminate %d\n", (int)f->do_step(c, t0 + h, h, fmi2True));
    printf("terminate_twice %d\n", (int)f->terminate(c));
    f->free_instance(c);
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
        if (!strcmp(kind, "fmu") && n_fmus < MAX_FMUS) {
            Fmu *f = &fmus[n_fmus++];
            char path[1024];
            if (sscanf(line, "fmu %1023s %127s %127s %1023s", path, f->model, f->guid,
                       f->uri) != 4)
                return 2;
            f->lib = LIBRARY_OPEN(path);
            if (!f->lib) {
                fprintf(stderr, "host: loading %s failed: %s\n", path, load_error());
                return 4;
            }
            f->instantiate = symbol(f, "fmi2Instantiate");
            f->free_instance = symbol(f, "fmi2FreeInstance");
            f->setup = symbol(f, "fmi2SetupExperiment");
            f->enter_init = symbol(f, "fmi2EnterInitializationMode");
            f->exit_init = symbol(f, "fmi2ExitInitializationMode");
            f->terminate = symbol(f, "fmi2Terminate");
            f->set_real = symbol(f, "fmi2SetReal");
            f->get_real = symbol(f, "fmi2GetReal");
            f->set_integer = symbol(f, "fmi2SetInteger");
            f->set_boolean = symbol(f, "fmi2SetBoolean");
            f->do_step = symbol(f, "fmi2DoStep");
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

    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    for (int i = 0; i < n_fmus && ok; i++) {
        Fmu *f = &fmus[i];
        f->c = f->instantiate(f->model, fmi2CoSimulation, f->guid, f->uri, &callbacks,
                              fmi2False, fmi2False);
        if (!f->c) {
            fprintf(stderr, "host: fmi2Instantiate of %s failed\n", f->model);
            ok = 0;
            break;
        }
        ok = check(f->setup(f->c, fmi2False, 0.0, t0, fmi2True, t_stop), "setup", f)
             && check(f->enter_init(f->c), "enterInitializationMode", f);
    }
    for (int k = 0; k < n_starts && ok; k++) {
        Start *s = &starts[k];
        Fmu *f = &fmus[s->fmu];
        fmi2Status st;
        if (s->type == 'R') {
            st = f->set_real(f->c, &s->vr, 1, &s->value);
        } else {
            const int v = (int)s->value;
            st = s->type == 'I' ? f->set_integer(f->c, &s->vr, 1, &v)
                                : f->set_boolean(f->c, &s->vr, 1, &v);
        }
        ok = check(st, "start value", f);
    }
    for (int i = 0; i < n_fmus && ok; i++)
        ok = check(fmus[i].exit_init(fmus[i].c), "exitInitializationMode", &fmus[i]);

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
                double v;
                Fmu *f = &fmus[records[k].fmu];
                ok = check(f->get_real(f->c, &records[k].vr, 1, &v), "getReal", f);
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
                double v;
                Fmu *src = &fmus[conns[k].from];
                ok = check(src->get_real(src->c, &conns[k].from_vr, 1, &v), "getReal", src)
                     && check(fmus[i].set_real(fmus[i].c, &conns[k].to_vr, 1, &v), "setReal",
                              &fmus[i]);
            }
            if (ok)
                ok = check(fmus[i].do_step(fmus[i].c, t, h, fmi2True), "doStep", &fmus[i]);
        }
    }
    if (csv && fclose(csv) != 0)
        ok = 0;
    for (int k = 0; k < n_records && ok; k++) {
        double v;
        Fmu *f = &fmus[records[k].fmu];
        ok = check(f->get_real(f->c, &records[k].vr, 1, &v), "getReal", f);
        if (ok)
            printf("%s %.17g\n", records[k].label, v);
    }
    printf("libpython_mapped %d\n", python_mapped());
    for (int i = 0; i < n_fmus; i++) {
        if (fmus[i].c) {
            if (ok)
                check(fmus[i].terminate(fmus[i].c), "terminate", &fmus[i]);
            fmus[i].free_instance(fmus[i].c);
        }
        if (fmus[i].lib)
            LIBRARY_CLOSE(fmus[i].lib);
    }
    return ok ? 0 : 1;
}
