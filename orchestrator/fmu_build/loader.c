/*
 * loader.c - "ttbi-fmu-loader": a small C shim that is binaries/linux64/<id>.so of the
 * project's pythonfmu 0.7.0 FMUs.  pythonfmu's own binary stays in the FMU (binaries/linux64/
 * <id>.pythonfmu.so) and receives every FMI call.  Compiled and put into the FMUs by
 * orchestrator/fmu_build/loader.py; users' view: docs/fmus.md ("Running the FMUs in other
 * tools").
 *
 * Why: pythonfmu's binary is built against the stable ABI without linking libpython
 * (undefined _Py_NoneStruct etc.), so a plain C host cannot dlopen it; it calls
 * Py_Initialize() itself, which derives sys.prefix from PATH (not from the build venv);
 * its library destructor uses a std::shared_ptr that was already destroyed (heap
 * corruption at exit); and it reports every Python exception as fmi2Fatal after releasing
 * the Python objects of the instance (any later call on that instance is a use-after-free).
 *
 * What this shim does:
 *  1. Locates a Python interpreter (first match wins):
 *       TTBI_FMU_PYTHON=<python executable>   asked for its config with `python -I -c ...`
 *       TTBI_FMU_LIBPYTHON=<libpythonX.Y.so>  that installation as it is (own sys.prefix)
 *       resources/ttbi_fmu_python.local.ini   site-specific override (same keys as below)
 *       resources/ttbi_fmu_python.ini         recorded when the FMU was built
 *       fallback: pythonX.Y, then python3 on PATH (asked for their config), then the
 *                 soname libpythonX.Y.so.1.0 through the ld.so cache (ldconfig).
 *     ini keys: version, libpython, executable, home, site_packages, requires,
 *               pythonfmu_binary, finalize.
 *     If the process already contains an initialized Python (fmpy, libcosimpy, ecospy in a
 *     Python process) that one is used and no second libpython is loaded.
 *  2. dlopen()s libpython RTLD_GLOBAL (after checking Py_GetVersion() against `version`),
 *     initializes it with Py_InitializeFromConfig (errors come back as PyStatus instead of
 *     aborting the host), program name = the recorded executable (a venv's python gives
 *     exactly the venv's sys.path, .pth files included), restores the host's SIGINT/SIGPIPE/
 *     SIGXFSZ dispositions, releases the GIL, then checks that `requires` and the slave
 *     module import.  Because Python is then already initialized, pythonfmu's PyState
 *     never initializes nor finalizes the interpreter.
 *  3. dlopen()s pythonfmu's binary RTLD_LOCAL and forwards all 34 FMI 2.0 co-simulation and
 *     common functions to it.
 *  4. Any failure before pythonfmu's fmi2Instantiate: fmi2Instantiate returns NULL after a
 *     message through the fmi2CallbackLogger naming what is missing and how to fix it.
 *  5. Status: a Python exception (pythonfmu: fmi2Fatal) becomes fmi2Error; the broken
 *     pythonfmu instance is never called again (not even fmi2FreeInstance) and fmi2Reset /
 *     fmi2SetFMUstate re-create it.  A message the slave logs with Fmi2Status.error/warning
 *     during a call raises that call's status to fmi2Error/fmi2Warning (so do_step can
 *     return fmi2Error: self.log(msg, Fmi2Status.error); return False).
 *  6. Exit: calls pythonfmu's finalizePythonInterpreter() exactly once from an atexit
 *     handler registered after pythonfmu's binary was loaded (so it runs before pythonfmu's
 *     static destructors, at exit or at dlclose of this shim); never finalizes Python
 *     unless finalize=yes (then only if this shim initialized it and no instance is alive).
 *  7. Threads: every host thread that calls in gets one persistent Python thread state
 *     (pythonfmu's PyGILState_Ensure/Release otherwise creates and destroys one per call).
 *  8. Buffers: fmi2GetReal / fmi2SetReal of FAST_MIN or more values hand the host's arrays
 *     to the slave as two memoryviews (its get_real_into / set_real_from), instead of
 *     pythonfmu's one Python int and float per value (0.11 us per value: 0.65 ms for the
 *     5 760 partial derivatives of the paper case's track).  The slave answers False for
 *     anything but a block of interface variables in step mode; then, as for a slave that
 *     has no such methods, the call goes through pythonfmu.
 *
 * Build:  cc -shared -fPIC -O2 -fvisibility=hidden -I<fmpy>/c-code -o <id>.so loader.c -ldl -lpthread
 * Debug:  TTBI_FMU_LOADER_DEBUG=1 prints each step to stderr.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <limits.h>
#include <link.h>
#include <pthread.h>
#include <signal.h>
#include <spawn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>
#include <wchar.h>

#include "fmi2Functions.h" /* FMI 2.0 headers (fmpy/c-code); FMI2_Export = visibility default */

extern char **environ;

#define TAG "[ttbi-fmu-loader] "
#define MSG_MAX 8192

/* ------------------------------------------------------------------------------------ */
/* small helpers                                                                        */
/* ------------------------------------------------------------------------------------ */

static int debug_on(void) {
    static int v = -1;
    if (v < 0) {
        const char *e = getenv("TTBI_FMU_LOADER_DEBUG");
        v = e && *e && strcmp(e, "0") != 0;
    }
    return v;
}

static void dbg(const char *fmt, ...) {
    if (!debug_on()) return;
    va_list ap;
    va_start(ap, fmt);
    fputs(TAG "debug: ", stderr);
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    va_end(ap);
}

/* append printf-style text to a bounded buffer */
static void cat(char *buf, size_t cap, const char *fmt, ...) {
    size_t n = strlen(buf);
    if (n + 1 >= cap) return;
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf + n, cap - n, fmt, ap);
    va_end(ap);
}

static int is_file(const char *p) {
    struct stat st;
    return p && *p && stat(p, &st) == 0 && S_ISREG(st.st_mode);
}

static int is_dir(const char *p) {
    struct stat st;
    return p && *p && stat(p, &st) == 0 && S_ISDIR(st.st_mode);
}

static void copy(char *dst, size_t cap, const char *src) {
    snprintf(dst, cap, "%s", src ? src : "");
}

static char *trim(char *s) {
    while (*s == ' ' || *s == '\t') s++;
    char *e = s + strlen(s);
    while (e > s && (e[-1] == ' ' || e[-1] == '\t' || e[-1] == '\r' || e[-1] == '\n')) *--e = 0;
    return s;
}

/* drop a trailing "; " separator */
static void chop_sep(char *s) {
    size_t n = strlen(s);
    if (n >= 2 && !strcmp(s + n - 2, "; ")) s[n - 2] = 0;
}

/* "3.11.7 (main, ...)" -> "3.11" */
static void major_minor(const char *version, char *out, size_t cap) {
    int a = 0, b = 0;
    if (version && sscanf(version, "%d.%d", &a, &b) == 2) snprintf(out, cap, "%d.%d", a, b);
    else copy(out, cap, "?");
}

/* ------------------------------------------------------------------------------------ */
/* configuration                                                                        */
/* ------------------------------------------------------------------------------------ */

typedef struct {
    char version[16];          /* Python major.minor the FMU was built for ("" = no check) */
    char libpython[PATH_MAX];  /* libpythonX.Y.so to dlopen                                */
    char executable[PATH_MAX]; /* program name for Python's path calculation (venv python) */
    char home[PATH_MAX];       /* PYTHONHOME, used only when there is no executable        */
    char site_packages[4 * PATH_MAX]; /* ':'-separated site dirs added with site.addsitedir */
    char requires[1024];       /* ','-separated modules that must import                   */
    char pythonfmu_binary[PATH_MAX]; /* pythonfmu's binary (relative to the FMU root)      */
    int finalize;              /* 1: Py_FinalizeEx at exit if we own Python and no instance */
    char origin[256];          /* where libpython/executable came from (for messages)      */
    char built_with[PATH_MAX]; /* executable recorded at build time (for messages)         */
} config_t;

/* read key = value lines; '#' and ';' start comments; [sections] are ignored.
 * *set gets bit 1 for libpython, bit 2 for executable. */
static int read_ini(const char *path, config_t *c, int *set) {
    FILE *f = fopen(path, "r");
    if (!f) return 0;
    char line[4 * PATH_MAX + 64];
    while (fgets(line, sizeof line, f)) {
        char *s = trim(line);
        if (!*s || *s == '#' || *s == ';' || *s == '[') continue;
        char *eq = strchr(s, '=');
        if (!eq) continue;
        *eq = 0;
        char *k = trim(s), *v = trim(eq + 1);
        if (!strcmp(k, "version")) copy(c->version, sizeof c->version, v);
        else if (!strcmp(k, "libpython")) { copy(c->libpython, sizeof c->libpython, v); *set |= 1; }
        else if (!strcmp(k, "executable")) { copy(c->executable, sizeof c->executable, v); *set |= 2; }
        else if (!strcmp(k, "home")) copy(c->home, sizeof c->home, v);
        else if (!strcmp(k, "site_packages")) copy(c->site_packages, sizeof c->site_packages, v);
        else if (!strcmp(k, "requires")) copy(c->requires, sizeof c->requires, v);
        else if (!strcmp(k, "pythonfmu_binary")) copy(c->pythonfmu_binary, sizeof c->pythonfmu_binary, v);
        else if (!strcmp(k, "finalize")) c->finalize = (*v == 'y' || *v == '1' || *v == 't');
    }
    fclose(f);
    return 1;
}

/* Ask a python executable for its configuration (the same query loader.py records). */
static const char QUERY_PY[] =
    "import os, sys, sysconfig, site\n"
    "v = sysconfig.get_config_var\n"
    "lib = ''\n"
    "for d in (v('LIBDIR'), os.path.join(sys.base_prefix, 'lib')):\n"
    "    for n in (v('INSTSONAME'), v('LDLIBRARY')):\n"
    "        if not lib and d and n and '.so' in n and os.path.isfile(os.path.join(d, n)):\n"
    "            lib = os.path.join(d, n)\n"
    "print('version=%d.%d' % sys.version_info[:2])\n"
    "print('libpython=' + lib)\n"
    "print('executable=' + sys.executable)\n"
    "print('home=' + sys.base_prefix)\n"
    "print('site_packages=' + os.pathsep.join(site.getsitepackages()))\n";

/* find a program on PATH (or, without PATH, on the default search path, as execvp does) */
static int which(const char *name, char *out, size_t cap) {
    if (strchr(name, '/')) { copy(out, cap, name); return is_file(out) ? 0 : -1; }
    char defpath[256] = "/bin:/usr/bin";
    const char *path = getenv("PATH");
    if (!path) { confstr(_CS_PATH, defpath, sizeof defpath); path = defpath; }
    for (const char *p = path; *p;) {
        const char *e = strchr(p, ':');
        size_t n = e ? (size_t)(e - p) : strlen(p);
        snprintf(out, cap, "%.*s/%s", (int)n, p, name);
        if (n && access(out, X_OK) == 0 && is_file(out)) return 0;
        if (!e) break;
        p = e + 1;
    }
    return -1;
}

/* Run `exe -I -c QUERY_PY` (exe searched on PATH if it has no '/'); fill c. 0 on success.
 * argv[0] is the absolute path: without PATH, Python could not compute sys.executable. */
static int query_python(const char *name, config_t *c, char *why, size_t cap) {
    char exe[PATH_MAX];
    if (which(name, exe, sizeof exe) != 0) {
        snprintf(why, cap, "'%s' not found%s", name, strchr(name, '/') ? "" : " on PATH");
        return -1;
    }
    int fd[2];
    if (pipe(fd) != 0) { snprintf(why, cap, "pipe: %s", strerror(errno)); return -1; }
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_adddup2(&fa, fd[1], 1);
    posix_spawn_file_actions_addclose(&fa, fd[0]);
    posix_spawn_file_actions_addopen(&fa, 2, "/dev/null", 0 /*O_RDONLY*/ | 01 /*O_WRONLY*/, 0);
    char *argv[] = {(char *)exe, "-I", "-c", (char *)QUERY_PY, NULL};
    pid_t pid;
    int rc = posix_spawn(&pid, exe, &fa, NULL, argv, environ);
    posix_spawn_file_actions_destroy(&fa);
    close(fd[1]);
    if (rc != 0) {
        close(fd[0]);
        snprintf(why, cap, "cannot run '%s': %s", exe, strerror(rc));
        return -1;
    }
    char out[8 * PATH_MAX] = "";
    size_t n = 0;
    ssize_t r;
    while (n + 1 < sizeof out && (r = read(fd[0], out + n, sizeof out - 1 - n)) > 0) n += r;
    out[n] = 0;
    close(fd[0]);
    int st = 0;
    while (waitpid(pid, &st, 0) < 0 && errno == EINTR) {}
    if (!WIFEXITED(st) || WEXITSTATUS(st) != 0 || !strstr(out, "version=")) {
        snprintf(why, cap, "'%s' did not answer the configuration query (status %d)", exe, st);
        return -1;
    }
    config_t q = *c;
    q.libpython[0] = q.executable[0] = q.home[0] = q.site_packages[0] = 0;
    char vers[16] = "";
    for (char *line = strtok(out, "\n"); line; line = strtok(NULL, "\n")) {
        char *eq = strchr(line, '=');
        if (!eq) continue;
        *eq = 0;
        const char *k = line, *v = eq + 1;
        if (!strcmp(k, "version")) copy(vers, sizeof vers, v);
        else if (!strcmp(k, "libpython")) copy(q.libpython, sizeof q.libpython, v);
        else if (!strcmp(k, "executable")) copy(q.executable, sizeof q.executable, v);
        else if (!strcmp(k, "home")) copy(q.home, sizeof q.home, v);
        else if (!strcmp(k, "site_packages")) copy(q.site_packages, sizeof q.site_packages, v);
    }
    if (c->version[0] && strcmp(vers, c->version) != 0) {
        snprintf(why, cap, "'%s' is Python %s, not %s", exe, vers, c->version);
        return -2;
    }
    if (!q.libpython[0]) {
        snprintf(why, cap, "'%s' (Python %s) has no shared libpython (built without --enable-shared?)",
                 exe, vers);
        return -1;
    }
    *c = q;
    return 0;
}

/* ------------------------------------------------------------------------------------ */
/* the part of the Python C API we use, resolved with dlsym (no link to libpython)       */
/* ------------------------------------------------------------------------------------ */

typedef struct { int type; const char *func; const char *err_msg; int exitcode; } py_status_t;
typedef void PyObj;

typedef struct {
    const char *(*GetVersion)(void);
    int (*IsInitialized)(void);
    wchar_t *(*DecodeLocale)(const char *, size_t *);
    void (*SetProgramName)(const wchar_t *); /* deprecated since 3.11, still exported in 3.13 */
    void (*ConfigInitPythonConfig)(void *);
    void (*ConfigClear)(void *);
    py_status_t (*InitializeFromConfig)(const void *);
    int (*StatusException)(py_status_t);
    void *(*SaveThread)(void);
    void (*RestoreThread)(void *);
    int (*GILEnsure)(void);
    void (*GILRelease)(int);
    void *(*GetThisThreadState)(void);
    void (*ThreadStateClear)(void *);
    void (*ThreadStateDeleteCurrent)(void); /* optional: else thread states are leaked */
    int (*FinalizeEx)(void);
    PyObj *(*CompileString)(const char *, const char *, int);
    PyObj *(*EvalCode)(PyObj *, PyObj *, PyObj *);
    PyObj *(*GetBuiltins)(void);
    PyObj *(*DictNew)(void);
    int (*DictSetItemString)(PyObj *, const char *, PyObj *);
    PyObj *(*DictGetItemString)(PyObj *, const char *);
    PyObj *(*UnicodeFromString)(const char *);
    PyObj *(*UnicodeAsUTF8String)(PyObj *);
    char *(*BytesAsString)(PyObj *);
    void (*DecRef)(PyObj *);
    void (*ErrClear)(void);
    /* the buffer path (optional: without any of them every call goes through pythonfmu) */
    PyObj *(*SysGetObject)(const char *);
    PyObj *(*DictGetItem)(PyObj *, PyObj *);
    int (*DictDelItem)(PyObj *, PyObj *);
    PyObj *(*LongFromUnsignedLong)(unsigned long);
    PyObj *(*GetAttrString)(PyObj *, const char *);
    PyObj *(*CallFunctionObjArgs)(PyObj *, ...);
    PyObj *(*MemoryViewFromMemory)(char *, ssize_t, int);
    void (*ErrFetch)(PyObj **, PyObj **, PyObj **);
    PyObj *(*ObjectStr)(PyObj *);
    int (*ObjectIsTrue)(PyObj *);
} pyapi_t;

static int resolve_pyapi(void *h, pyapi_t *a, char *why, size_t cap) {
#define R(field, sym, required)                                                            \
    do {                                                                                   \
        *(void **)&a->field = dlsym(h, sym);                                               \
        if (!a->field && required) { snprintf(why, cap, "symbol %s missing", sym); return -1; } \
    } while (0)
    R(GetVersion, "Py_GetVersion", 1);
    R(IsInitialized, "Py_IsInitialized", 1);
    R(DecodeLocale, "Py_DecodeLocale", 1);
    R(SetProgramName, "Py_SetProgramName", 0);
    R(ConfigInitPythonConfig, "PyConfig_InitPythonConfig", 1);
    R(ConfigClear, "PyConfig_Clear", 1);
    R(InitializeFromConfig, "Py_InitializeFromConfig", 1);
    R(StatusException, "PyStatus_Exception", 1);
    R(SaveThread, "PyEval_SaveThread", 1);
    R(RestoreThread, "PyEval_RestoreThread", 1);
    R(GILEnsure, "PyGILState_Ensure", 1);
    R(GILRelease, "PyGILState_Release", 1);
    R(GetThisThreadState, "PyGILState_GetThisThreadState", 1);
    R(ThreadStateClear, "PyThreadState_Clear", 1);
    R(ThreadStateDeleteCurrent, "PyThreadState_DeleteCurrent", 0);
    R(FinalizeEx, "Py_FinalizeEx", 1);
    R(CompileString, "Py_CompileString", 1);
    R(EvalCode, "PyEval_EvalCode", 1);
    R(GetBuiltins, "PyEval_GetBuiltins", 1);
    R(DictNew, "PyDict_New", 1);
    R(DictSetItemString, "PyDict_SetItemString", 1);
    R(DictGetItemString, "PyDict_GetItemString", 1);
    R(UnicodeFromString, "PyUnicode_FromString", 1);
    R(UnicodeAsUTF8String, "PyUnicode_AsUTF8String", 1);
    R(BytesAsString, "PyBytes_AsString", 1);
    R(DecRef, "Py_DecRef", 1);
    R(ErrClear, "PyErr_Clear", 1);
    R(SysGetObject, "PySys_GetObject", 0);
    R(DictGetItem, "PyDict_GetItem", 0);
    R(DictDelItem, "PyDict_DelItem", 0);
    R(LongFromUnsignedLong, "PyLong_FromUnsignedLong", 0);
    R(GetAttrString, "PyObject_GetAttrString", 0);
    R(CallFunctionObjArgs, "PyObject_CallFunctionObjArgs", 0);
    R(MemoryViewFromMemory, "PyMemoryView_FromMemory", 0);
    R(ErrFetch, "PyErr_Fetch", 0);
    R(ObjectStr, "PyObject_Str", 0);
    R(ObjectIsTrue, "PyObject_IsTrue", 0);
#undef R
    return 0;
}

/* ------------------------------------------------------------------------------------ */
/* pythonfmu's entry points                                                             */
/* ------------------------------------------------------------------------------------ */

#define FMI2_FUNCTIONS(X)                                                                  \
    X(fmi2GetTypesPlatform) X(fmi2GetVersion) X(fmi2SetDebugLogging) X(fmi2Instantiate)    \
    X(fmi2FreeInstance) X(fmi2SetupExperiment) X(fmi2EnterInitializationMode)              \
    X(fmi2ExitInitializationMode) X(fmi2Terminate) X(fmi2Reset) X(fmi2GetReal)            \
    X(fmi2GetInteger) X(fmi2GetBoolean) X(fmi2GetString) X(fmi2SetReal) X(fmi2SetInteger) \
    X(fmi2SetBoolean) X(fmi2SetString) X(fmi2GetFMUstate) X(fmi2SetFMUstate)              \
    X(fmi2FreeFMUstate) X(fmi2SerializedFMUstateSize) X(fmi2SerializeFMUstate)            \
    X(fmi2DeSerializeFMUstate) X(fmi2GetDirectionalDerivative)                             \
    X(fmi2SetRealInputDerivatives) X(fmi2GetRealOutputDerivatives) X(fmi2DoStep)           \
    X(fmi2CancelStep) X(fmi2GetStatus) X(fmi2GetRealStatus) X(fmi2GetIntegerStatus)        \
    X(fmi2GetBooleanStatus) X(fmi2GetStringStatus)

typedef struct {
#define X(name) name##TYPE *name;
    FMI2_FUNCTIONS(X)
#undef X
    void (*finalizePythonInterpreter)(void);
} pythonfmu_t;

/* ------------------------------------------------------------------------------------ */
/* global state of this shim (one copy per FMU binary; Python itself is per process)     */
/* ------------------------------------------------------------------------------------ */

static pthread_mutex_t g_lock = PTHREAD_MUTEX_INITIALIZER;
static pythonfmu_t P;             /* pythonfmu's functions, valid when g_ready           */
static int g_ready;               /* Python usable and pythonfmu's binary loaded          */
static int g_init_failed;         /* Py_InitializeFromConfig failed: never try again      */
static pyapi_t g_py;
static void *g_libpython;         /* our handle (NULL: symbols came from the process)     */
static int g_owner;               /* this shim initialized Python                         */
static void *g_main_tstate;       /* thread state saved after initialization (owner only) */
static pthread_t g_init_thread;
static void *g_pythonfmu;         /* handle of pythonfmu's binary (never dlclose'd)       */
static int g_pythonfmu_finalized; /* finalizePythonInterpreter() called                   */
static int g_live;                /* instances alive                                      */
static config_t g_cfg;
static char g_self[PATH_MAX];     /* path of this shim                                    */

/* ------------------------------------------------------------------------------------ */
/* instances                                                                            */
/* ------------------------------------------------------------------------------------ */

typedef struct {
    fmi2Component inner;           /* pythonfmu's component                               */
    int dead;                      /* pythonfmu's instance released its Python objects    */
    int leaked;                    /* dead pythonfmu components left allocated (safe)     */
    fmi2CallbackFunctions host;    /* the host's callbacks (copied)                       */
    fmi2CallbackFunctions cb;      /* what pythonfmu sees: logger = log_trampoline         */
    int host_logging;              /* loggingOn as the host wants it                      */
    fmi2Status logged;             /* highest status the slave logged during this call    */
    int py_exception;              /* pythonfmu logged "Fatal py exception" in this call   */
    char *name, *guid, *resloc;    /* fmi2Instantiate arguments, for re-instantiation      */
    void *thread;                  /* last calling thread (already attached to Python)    */
    fmi2Boolean visible;
    PyObj *fast_get, *fast_set;    /* the slave's get_real_into / set_real_from, or NULL   */
} inst_t;

/* Python thread states.  pythonfmu wraps every call in PyGILState_Ensure/Release
 * (PySlaveInstance.cpp:122-127).  On a thread that has no Python thread state, Ensure creates
 * one and Release destroys it again: ~15 us per FMI call instead of ~1.2 us (measured on a
 * 2-core x86-64 machine).  Without the loader this is every call, since pythonfmu initializes Python on its
 * private worker thread.  So each host thread that calls in gets one persistent thread state
 * (created once, GIL released at once), deleted by a pthread key destructor at thread exit. */
typedef struct { void *tstate; int gil; } tattach_t;
static pthread_key_t g_tkey;
static int g_tkey_ok;
static __thread int t_attached;

static void thread_detach(void *p) {
    tattach_t *a = (tattach_t *)p;
    /* glibc has already cleared Python's own TSS key of this thread here (keys are cleared in
     * creation order), so PyGILState_Release would abort: delete the state explicitly. */
    if (g_ready && g_py.IsInitialized() && g_py.ThreadStateDeleteCurrent) {
        g_py.RestoreThread(a->tstate);
        g_py.ThreadStateClear(a->tstate);
        g_py.ThreadStateDeleteCurrent(); /* also releases the GIL */
    }
    free(a);
}

/* an inline per-thread identity: the thread pointer (%fs base on x86-64) */
static inline void *thread_id(void) {
#if (defined(__x86_64__) || defined(__aarch64__)) && defined(__GNUC__) && __GNUC__ >= 11
    return __builtin_thread_pointer();
#else
    return (void *)pthread_self();
#endif
}

static void attach_thread_slow(inst_t *w) {
    w->thread = thread_id();
    if (t_attached) return;
    t_attached = 1;
    if (!g_tkey_ok || g_py.GetThisThreadState()) return; /* init thread or a Python thread */
    tattach_t *a = (tattach_t *)malloc(sizeof *a);
    if (!a) return;
    a->gil = g_py.GILEnsure();
    a->tstate = g_py.SaveThread();
    pthread_setspecific(g_tkey, a);
}

/* called at the start of every forwarded call */
static inline void begin(inst_t *w) {
    if (__builtin_expect(w->thread != thread_id(), 0)) attach_thread_slow(w);
    w->logged = fmi2OK;
    w->py_exception = 0;
}

/* FMI loggers take a printf format: escape '%' so text is printed literally by hosts that
 * format it (the FMI 2.0 convention) and stays readable for hosts that do not. */
static void host_log(const fmi2CallbackFunctions *cb, fmi2String name, fmi2Status st,
                     fmi2String cat, const char *msg) {
    char stack[1024], *esc = stack;
    size_t n = strlen(msg), pct = 0;
    for (size_t i = 0; i < n; i++) pct += msg[i] == '%';
    if (pct) {
        if (n + pct + 1 > sizeof stack) esc = malloc(n + pct + 1);
        if (!esc) return;
        char *o = esc;
        for (size_t i = 0; i < n; i++) { *o++ = msg[i]; if (msg[i] == '%') *o++ = '%'; }
        *o = 0;
        msg = esc;
    }
    if (cb && cb->logger) cb->logger(cb->componentEnvironment, name, st, cat, msg);
    else fprintf(stderr, "%s: %s\n", name ? name : "?", msg);
    if (esc != stack) free(esc);
}

/* pythonfmu -> host.  pythonfmu is always instantiated with loggingOn = fmi2True (it drops
 * even its fatal messages otherwise, Logger.hpp:36); the host's loggingOn is applied here:
 * messages of status >= fmi2Warning always pass, fmi2OK messages only with loggingOn. */
static void log_trampoline(fmi2ComponentEnvironment env, fmi2String name, fmi2Status st,
                           fmi2String cat, fmi2String msg, ...) {
    inst_t *w = (inst_t *)env;
    if (!msg) msg = "";
    if (st == fmi2Fatal && strncmp(msg, "Fatal py exception encountered", 30) == 0) {
        w->py_exception = 1;   /* PySlaveInstance.cpp:638, a Python exception            */
        st = fmi2Error;        /* reported to the host as what it is: an instance error   */
    }
    if (st > w->logged) w->logged = st;
    if (!w->host_logging && (st == fmi2OK || st == fmi2Pending)) return;
    host_log(&w->host, name, st, cat, msg);
}

static void loader_log(const fmi2CallbackFunctions *cb, fmi2String name, fmi2Status st,
                       const char *fmt, ...) {
    char msg[MSG_MAX];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    dbg("log (%d): %s", (int)st, msg);
    host_log(cb, name, st, st >= fmi2Error ? "logStatusError" : st == fmi2Warning ? "logStatusWarning" : "logAll", msg);
}

/* ------------------------------------------------------------------------------------ */
/* exit safety                                                                           */
/* ------------------------------------------------------------------------------------ */

/* Registered with atexit() right after pythonfmu's binary was loaded: it therefore runs
 * before pythonfmu's own static destructor (registered earlier by its static initializer;
 * exit handlers run in reverse order) both at exit() and at dlclose() of this shim. */
static void loader_atexit(void) {
    pthread_mutex_lock(&g_lock);
    /* 1. pythonfmu: reset its static std::shared_ptr<PyState> while it is still alive.  Its
     *    __attribute__((destructor)) onLibraryUnload() calls finalizePythonInterpreter()
     *    again after the static destructor ran (PySlaveInstance.cpp:667/693-725): with the
     *    pointer already empty both become no-ops.  ~PyState only joins its worker thread,
     *    which exited at once because Python was already initialized (PyState.hpp:48-58). */
    if (P.finalizePythonInterpreter && !g_pythonfmu_finalized) {
        g_pythonfmu_finalized = 1;
        P.finalizePythonInterpreter();
        dbg("called pythonfmu's finalizePythonInterpreter()");
    }
    /* 2. Python: only if we own it.  Never touch it when it belongs to the host (a Python
     *    host has already finalized it when C exit handlers run). */
    if (g_owner && g_py.IsInitialized && g_py.IsInitialized()) {
        if (g_cfg.finalize && g_live == 0 && pthread_equal(pthread_self(), g_init_thread)) {
            g_py.RestoreThread(g_main_tstate);
            int rc = g_py.FinalizeEx();
            dbg("Py_FinalizeEx() -> %d", rc);
        } else {
            int gs = g_py.GILEnsure(); /* flush what the slaves printed; keep the interpreter */
            PyObj *code = g_py.CompileString(
                "import sys\nfor f in (sys.stdout, sys.stderr):\n"
                "    try: f.flush()\n    except Exception: pass\n", "<ttbi-fmu-loader>", 257);
            if (code) {
                PyObj *g = g_py.DictNew();
                g_py.DictSetItemString(g, "__builtins__", g_py.GetBuiltins());
                PyObj *r = g_py.EvalCode(code, g, g);
                if (r) g_py.DecRef(r); else g_py.ErrClear();
                g_py.DecRef(g);
                g_py.DecRef(code);
            } else g_py.ErrClear();
            g_py.GILRelease(gs);
        }
    }
    g_ready = 0;
    pthread_mutex_unlock(&g_lock);
}

/* ------------------------------------------------------------------------------------ */
/* finding, loading, initializing Python                                                 */
/* ------------------------------------------------------------------------------------ */

static int find_loaded_cb(struct dl_phdr_info *info, size_t size, void *data) {
    (void)size;
    const char *base = strrchr(info->dlpi_name, '/');
    base = base ? base + 1 : info->dlpi_name;
    if (strncmp(base, "libpython3", 10) == 0) {
        copy((char *)data, PATH_MAX, info->dlpi_name);
        return 1;
    }
    return 0;
}

/* Python already in the process?  1: initialized (use it), 0: none, fills *handle. */
static int python_in_process(void **handle, char *lib) {
    *handle = NULL;
    lib[0] = 0;
    int (*isinit)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    if (isinit) { /* python executable, or libpython loaded RTLD_GLOBAL */
        *handle = RTLD_DEFAULT;
        copy(lib, PATH_MAX, "(process)");
        return isinit() ? 1 : 2;
    }
    /* loaded RTLD_LOCAL by someone (e.g. a plug-in): promote to global, never load a 2nd one */
    if (dl_iterate_phdr(find_loaded_cb, lib)) {
        void *h = dlopen(lib, RTLD_NOW | RTLD_NOLOAD | RTLD_GLOBAL);
        if (h) {
            *handle = h;
            isinit = (int (*)(void))dlsym(h, "Py_IsInitialized");
            return isinit && isinit() ? 1 : 2;
        }
    }
    return 0;
}

/* Run the import check (GIL held by the caller).  0 ok, -1 with a message in why. */
static const char CHECK_PY[] =
    "import sys\n"
    "def _ttbi_check():\n"
    "    import importlib, os, site, traceback\n"
    "    for d in [p for p in site_dirs.split(os.pathsep) if p]:\n"
    "        if os.path.isdir(d) and d not in sys.path:\n"
    "            site.addsitedir(d)\n"
    "    info = 'Python %s (executable %s, sys.prefix %s)' % (sys.version.split()[0],\n"
    "           sys.executable or '?', sys.prefix)\n"
    "    missing = []\n"
    "    for m in [x.strip() for x in requires.split(',') if x.strip()]:\n"
    "        try:\n"
    "            importlib.import_module(m)\n"
    "        except BaseException as e:\n"
    "            missing.append('%s (%s: %s)' % (m, type(e).__name__, e))\n"
    "    err = ''\n"
    "    if not missing and module:\n"
    "        if resources not in sys.path:\n"
    "            sys.path.insert(0, resources)\n"  /* pythonfmu does the same, PySlaveInstance.cpp:148 */
    "        try:\n"
    "            importlib.import_module(module)\n"
    "        except ImportError as e:\n"
    "            if e.name and e.name != module:\n"
    "                missing.append('%s (%s: %s)' % (e.name, type(e).__name__, e))\n"
    "            else:\n"
    "                err = '%s: %s' % (type(e).__name__, e)\n"
    "        except BaseException as e:\n"
    "            tb = traceback.extract_tb(e.__traceback__)\n"
    "            where = (' at %s:%d' % (tb[-1].filename, tb[-1].lineno)) if tb else ''\n"
    "            err = '%s: %s%s' % (type(e).__name__, e, where)\n"
    "    return info, '; '.join(missing), err\n"
    "try:\n"
    "    info, missing, err = _ttbi_check()\n"
    "except BaseException as e:\n"
    "    info, missing, err = '?', '', 'import check failed: %r' % (e,)\n"
    "del _ttbi_check\n";

static int get_str(PyObj *dict, const char *key, char *out, size_t cap) {
    out[0] = 0;
    PyObj *o = g_py.DictGetItemString(dict, key); /* borrowed */
    if (!o) return -1;
    PyObj *b = g_py.UnicodeAsUTF8String(o);
    if (!b) { g_py.ErrClear(); return -1; }
    copy(out, cap, g_py.BytesAsString(b));
    g_py.DecRef(b);
    return 0;
}

static void set_str(PyObj *dict, const char *key, const char *val) {
    PyObj *s = g_py.UnicodeFromString(val);
    g_py.DictSetItemString(dict, key, s);
    g_py.DecRef(s);
}

static int run_check(const char *site_dirs, const char *requires, const char *resources,
                     const char *module, char *info, char *missing, char *err, size_t cap) {
    info[0] = missing[0] = err[0] = 0;
    PyObj *code = g_py.CompileString(CHECK_PY, "<ttbi-fmu-loader>", 257 /* Py_file_input */);
    if (!code) { g_py.ErrClear(); copy(err, cap, "internal error compiling the check"); return -1; }
    PyObj *g = g_py.DictNew();
    g_py.DictSetItemString(g, "__builtins__", g_py.GetBuiltins());
    set_str(g, "site_dirs", site_dirs);
    set_str(g, "requires", requires);
    set_str(g, "resources", resources);
    set_str(g, "module", module);
    PyObj *r = g_py.EvalCode(code, g, g);
    if (r) g_py.DecRef(r);
    else { g_py.ErrClear(); copy(err, cap, "internal error running the check"); }
    get_str(g, "info", info, cap);
    get_str(g, "missing", missing, cap);
    if (!err[0]) get_str(g, "err", err, cap);
    g_py.DecRef(g);
    g_py.DecRef(code);
    return (missing[0] || err[0]) ? -1 : 0;
}

/* dlopen a libpython, check its version, promote to RTLD_GLOBAL.  NULL + why on error. */
static void *open_libpython(const char *lib, const char *want, char *why, size_t cap) {
    void *h = dlopen(lib, RTLD_NOW | RTLD_LOCAL);
    if (!h) { snprintf(why, cap, "cannot load '%s': %s", lib, dlerror()); return NULL; }
    const char *(*ver)(void) = (const char *(*)(void))dlsym(h, "Py_GetVersion");
    char mm[16];
    major_minor(ver ? ver() : NULL, mm, sizeof mm);
    if (want[0] && strcmp(mm, want) != 0) {
        char full[32] = "?";
        if (ver) sscanf(ver(), "%31s", full); /* "3.12.1 (main, ...)" -> "3.12.1" */
        snprintf(why, cap, "'%s' is Python %s, but this FMU was built for Python %s", lib, full, want);
        dlclose(h); /* not initialized: safe to unload, and it must not stay global */
        return NULL;
    }
    /* pythonfmu's binary has undefined Py* symbols that must resolve in the global scope */
    void *g = dlopen(lib, RTLD_NOW | RTLD_NOLOAD | RTLD_GLOBAL);
    if (g) dlclose(h);
    return g ? g : h;
}

/* resources dir from the fmuResourceLocation URI (file:///a/b%20c -> /a/b c) */
static void uri_to_path(const char *uri, char *out, size_t cap) {
    out[0] = 0;
    if (!uri) return;
    const char *p = uri;
    if (!strncmp(p, "file://localhost/", 17)) p += 16;
    else if (!strncmp(p, "file:///", 8)) p += 7;
    else if (!strncmp(p, "file:/", 6)) p += 5;
    size_t o = 0;
    for (; *p && o + 1 < cap; p++) {
        if (p[0] == '%' && p[1] && p[2]) {
            char hx[3] = {p[1], p[2], 0};
            out[o++] = (char)strtol(hx, NULL, 16);
            p += 2;
        } else out[o++] = *p;
    }
    out[o] = 0;
    while (o > 1 && out[o - 1] == '/') out[--o] = 0;
}

/* The whole bring-up: config, Python, import check, pythonfmu's binary.  Called with
 * g_lock held from fmi2Instantiate.  0 on success; otherwise msg explains. */
static int ensure_ready(const char *resources, char *msg, size_t cap) {
    char why[2048] = "", tried[4096] = "";
    if (g_ready) return 0;
    if (g_init_failed) {
        snprintf(msg, cap, TAG "Python failed to initialize earlier in this process; it cannot be "
                 "retried. Fix the cause reported before and restart the program.");
        return -1;
    }

    /* ---- configuration ------------------------------------------------------------- */
    config_t c;
    memset(&c, 0, sizeof c);
    char root[PATH_MAX], ini[PATH_MAX + 64], slavemod[256] = "";
    copy(root, sizeof root, g_self);                 /* <root>/binaries/linux64/<id>.so */
    for (int i = 0; i < 3; i++) { char *s = strrchr(root, '/'); if (s) *s = 0; }
    int rec = 0, loc = 0;
    snprintf(ini, sizeof ini, "%s/ttbi_fmu_python.ini", resources);
    if (read_ini(ini, &c, &rec)) copy(c.origin, sizeof c.origin, "resources/ttbi_fmu_python.ini");
    copy(c.built_with, sizeof c.built_with, c.executable);
    snprintf(ini, sizeof ini, "%s/ttbi_fmu_python.local.ini", resources);
    if (read_ini(ini, &c, &loc) && loc) {
        copy(c.origin, sizeof c.origin, "resources/ttbi_fmu_python.local.ini");
        if (loc == 2) { /* an executable alone: ask it for libpython, home, site-packages */
            c.libpython[0] = c.home[0] = c.site_packages[0] = 0;
        }
    }
    const char *e_py = getenv("TTBI_FMU_PYTHON"), *e_lib = getenv("TTBI_FMU_LIBPYTHON");
    const char *e_site = getenv("TTBI_FMU_SITE_PACKAGES"), *e_fin = getenv("TTBI_FMU_FINALIZE");
    if (e_fin && *e_fin) c.finalize = (*e_fin == '1' || *e_fin == 'y');
    int explicit_choice = 0;
    if (e_py && *e_py) {
        explicit_choice = 1;
        int rc = query_python(e_py, &c, why, sizeof why);
        if (rc != 0) {
            snprintf(msg, cap, TAG "TTBI_FMU_PYTHON=%s cannot be used: %s. Fix: set TTBI_FMU_PYTHON "
                     "to a Python %s interpreter with a shared libpython, or unset it.%s%s%s",
                     e_py, why, c.version[0] ? c.version : "3",
                     c.built_with[0] ? " The FMU was built with " : "", c.built_with, c.built_with[0] ? "." : "");
            return -1;
        }
        copy(c.origin, sizeof c.origin, "TTBI_FMU_PYTHON");
    } else if (e_lib && *e_lib) {
        /* a libpython alone: use that installation as it is (its own sys.prefix) */
        explicit_choice = 1;
        copy(c.libpython, sizeof c.libpython, e_lib);
        c.executable[0] = c.home[0] = c.site_packages[0] = 0;
        copy(c.origin, sizeof c.origin, "TTBI_FMU_LIBPYTHON");
    }
    if (!c.pythonfmu_binary[0]) {                    /* default: next to this shim */
        copy(c.pythonfmu_binary, sizeof c.pythonfmu_binary, g_self);
        char *dot = strrchr(c.pythonfmu_binary, '.');
        if (dot && !strcmp(dot, ".so")) *dot = 0;
        cat(c.pythonfmu_binary, sizeof c.pythonfmu_binary, ".pythonfmu.so");
    } else if (c.pythonfmu_binary[0] != '/') {
        char tmp[PATH_MAX * 2];
        snprintf(tmp, sizeof tmp, "%s/%s", root, c.pythonfmu_binary);
        copy(c.pythonfmu_binary, sizeof c.pythonfmu_binary, tmp);
    }
    snprintf(ini, sizeof ini, "%s/slavemodule.txt", resources);
    FILE *sm = fopen(ini, "r");
    if (!sm || !fgets(slavemod, sizeof slavemod, sm)) {
        if (sm) fclose(sm);
        snprintf(msg, cap, TAG "'%s' is missing or empty: the resources directory '%s' is not the one "
                 "of a pythonfmu FMU (pythonfmu itself would dereference a NULL class there). Fix: "
                 "pass the FMU's resources URI to fmi2Instantiate.", ini, resources);
        return -1;
    }
    fclose(sm);
    copy(slavemod, sizeof slavemod, trim(slavemod));
    if (!is_file(c.pythonfmu_binary)) {
        snprintf(msg, cap, TAG "pythonfmu's binary '%s' is missing from the FMU. Fix: rebuild the FMU "
                 "(ttbi build-fmus: it keeps pythonfmu's binary as <id>.pythonfmu.so).",
                 c.pythonfmu_binary);
        return -1;
    }
    dbg("config: version=%s libpython=%s executable=%s home=%s site=%s requires=%s (origin %s)",
        c.version, c.libpython, c.executable, c.home, c.site_packages, c.requires, c.origin);

    /* ---- Python: the host's, or ours ------------------------------------------------- */
    void *h = NULL;
    char inproc[PATH_MAX];
    int state = python_in_process(&h, inproc);
    int host_python = (state == 1);
    char version_warning[4096] = "";
    if (state) {
        if (resolve_pyapi(h, &g_py, why, sizeof why) != 0) {
            snprintf(msg, cap, TAG "the Python already in this process (%s) is unusable: %s", inproc, why);
            return -1;
        }
        char mm[16];
        major_minor(g_py.GetVersion(), mm, sizeof mm);
        dbg("Python %s already in the process (%s), %s", mm, inproc, host_python ? "initialized" : "not initialized");
        if (c.version[0] && strcmp(mm, c.version) != 0) {
            if (!host_python) {
                snprintf(msg, cap, TAG "this process already contains Python %s (%s, not initialized), "
                         "but the FMU was built for Python %s; a second libpython cannot be loaded "
                         "safely. Fix: run the FMU in a process without Python %s, or rebuild it.",
                         mm, inproc, c.version, mm);
                return -1;
            }
            snprintf(version_warning, sizeof version_warning, "the host process runs Python %s, "
                     "the FMU was built for Python %s; trying anyway (pythonfmu uses the stable ABI)",
                     mm, c.version);
        }
        g_libpython = (h == RTLD_DEFAULT) ? NULL : h;
    } else {
        /* candidates: explicit choice, else recorded, else fallbacks */
        void *lib = NULL;
        if (c.libpython[0]) {
            lib = open_libpython(c.libpython, c.version, why, sizeof why);
            if (!lib) {
                if (explicit_choice || strstr(why, "built for")) {
                    snprintf(msg, cap, TAG "%s %s (from %s). Fix: set TTBI_FMU_PYTHON to a Python %s "
                             "interpreter (or TTBI_FMU_LIBPYTHON to its libpython%s.so.1.0), or unset "
                             "the override.%s%s%s",
                             strstr(why, "built for") ? "Python version mismatch:" : "no usable Python:",
                             why, c.origin, c.version[0] ? c.version : "3", c.version[0] ? c.version : "3",
                             c.built_with[0] ? " The FMU was built with " : "", c.built_with, c.built_with[0] ? "." : "");
                    return -1;
                }
                cat(tried, sizeof tried, "recorded libpython (%s): %s; ", c.origin, why);
            }
        } else cat(tried, sizeof tried, "no libpython recorded in resources/ttbi_fmu_python.ini; ");
        if (!lib && c.executable[0] && c.libpython[0] == 0) {
            /* an executable without libpython: ask it */
            if (query_python(c.executable, &c, why, sizeof why) == 0)
                lib = open_libpython(c.libpython, c.version, why, sizeof why);
            if (!lib) cat(tried, sizeof tried, "%s: %s; ", c.executable, why);
        }
        if (!lib) { /* fallback 1: pythonX.Y / python3 on PATH, asked for their config */
            char name[32];
            const char *cands[2] = {NULL, "python3"};
            if (c.version[0]) { snprintf(name, sizeof name, "python%s", c.version); cands[0] = name; }
            for (int i = 0; i < 2 && !lib; i++) {
                if (!cands[i]) continue;
                config_t q = c;
                if (query_python(cands[i], &q, why, sizeof why) == 0 &&
                    (lib = open_libpython(q.libpython, c.version, why, sizeof why))) {
                    c = q;
                    snprintf(c.origin, sizeof c.origin, "fallback: %s on PATH", cands[i]);
                } else cat(tried, sizeof tried, "%s on PATH: %s; ", cands[i], why);
            }
        }
        if (!lib && c.version[0]) { /* fallback 2: the ld.so cache (ldconfig -p) */
            char soname[64];
            snprintf(soname, sizeof soname, "libpython%s.so.1.0", c.version);
            if ((lib = open_libpython(soname, c.version, why, sizeof why))) {
                copy(c.libpython, sizeof c.libpython, soname);
                c.executable[0] = c.home[0] = 0;
                snprintf(c.origin, sizeof c.origin, "fallback: %s from the ld.so cache", soname);
            } else cat(tried, sizeof tried, "%s via ldconfig: %s; ", soname, why);
        }
        chop_sep(tried);
        if (!lib) {
            snprintf(msg, cap, TAG "no Python %s found for this FMU. Tried: %s. Fix: install Python %s "
                     "with a shared libpython and the slave's packages, then set TTBI_FMU_PYTHON=/path/to/"
                     "python%s (or write 'executable = ...' into resources/ttbi_fmu_python.local.ini).",
                     c.version[0] ? c.version : "3", tried, c.version[0] ? c.version : "3",
                     c.version[0] ? c.version : "3");
            return -1;
        }
        if (tried[0]) /* the recorded interpreter was not usable: say which one we use */
            snprintf(version_warning, sizeof version_warning, "using %s (%s); %s", c.libpython,
                     c.origin, tried);
        g_libpython = lib;
        if (resolve_pyapi(lib, &g_py, why, sizeof why) != 0) {
            snprintf(msg, cap, TAG "'%s' is not a usable libpython: %s", c.libpython, why);
            return -1;
        }
        state = 2;
    }

    chop_sep(version_warning);

    if (!host_python) {
        /* ---- initialize Python ourselves (pythonfmu would do Py_Initialize() itself,
         *      PyState.hpp:49-55, with a sys.prefix that depends on PATH) -------------- */
        static _Alignas(16) unsigned char pyconfig[16384]; /* > sizeof(PyConfig), opaque */
        struct sigaction old[3];
        int sigs[3] = {SIGINT, SIGPIPE, SIGXFSZ};
        for (int i = 0; i < 3; i++) sigaction(sigs[i], NULL, &old[i]);
        char *old_home = getenv("PYTHONHOME") ? strdup(getenv("PYTHONHOME")) : NULL;
        int set_home = 0;
        if (c.executable[0] && is_file(c.executable) && g_py.SetProgramName) {
            /* the venv's python: Python's getpath reads its pyvenv.cfg -> venv sys.path */
            g_py.SetProgramName(g_py.DecodeLocale(c.executable, NULL));
            dbg("program name %s", c.executable);
        } else if (c.home[0] && is_dir(c.home)) {
            setenv("PYTHONHOME", c.home, 1);
            set_home = 1;
            dbg("PYTHONHOME %s", c.home);
        }
        memset(pyconfig, 0, sizeof pyconfig);
        g_py.ConfigInitPythonConfig(pyconfig);
        py_status_t st = g_py.InitializeFromConfig(pyconfig);
        g_py.ConfigClear(pyconfig);
        if (set_home) { if (old_home) setenv("PYTHONHOME", old_home, 1); else unsetenv("PYTHONHOME"); }
        free(old_home);
        for (int i = 0; i < 3; i++) sigaction(sigs[i], &old[i], NULL); /* host keeps its signals */
        if (g_py.StatusException(st)) {
            g_init_failed = 1;
            char full[32] = "?";
            sscanf(g_py.GetVersion(), "%31s", full);
            snprintf(msg, cap, TAG "Python %s (%s, from %s) could not be initialized: %s%s%s. Program "
                     "name '%s', PYTHONHOME '%s'. Fix: %scheck that this installation's standard library is "
                     "complete, or point TTBI_FMU_PYTHON to another Python %s.",
                     full, c.libpython, c.origin, st.err_msg ? st.err_msg : "?",
                     st.func ? " in " : "", st.func ? st.func : "", c.executable,
                     getenv("PYTHONHOME") ? getenv("PYTHONHOME") : (set_home ? c.home : ""),
                     getenv("PYTHONHOME") ? "unset the host's PYTHONHOME (it overrides the FMU's "
                                            "interpreter), " : "", c.version);
            return -1;
        }
        g_owner = 1;
        g_init_thread = pthread_self();
        dbg("initialized %s from %s", c.libpython, c.origin);
    }

    /* ---- the import check (slave module and `requires`) ---------------------------- */
    if (e_site && *e_site) { /* extra site dirs, in front of the interpreter's */
        char tmp[sizeof c.site_packages];
        snprintf(tmp, sizeof tmp, "%s%s%s", e_site, c.site_packages[0] ? ":" : "", c.site_packages);
        copy(c.site_packages, sizeof c.site_packages, tmp);
    }
    char info[1024], missing[2048], err[2048];
    int gs = 0;
    if (host_python) gs = g_py.GILEnsure();
    int bad = run_check(host_python ? (e_site ? e_site : "") : c.site_packages, c.requires,
                        resources, slavemod, info, missing, err, sizeof missing);
    if (bad && host_python && missing[0] && !version_warning[0] && c.site_packages[0]) {
        /* the host's Python lacks a package: append the build environment's site dirs */
        if (run_check(c.site_packages, c.requires, resources, slavemod, info, missing, err,
                      sizeof missing) == 0) {
            snprintf(version_warning, sizeof version_warning, "the host's Python lacked a package of "
                     "the slave; appended %s to its sys.path", c.site_packages);
            bad = 0;
        }
    }
    if (host_python) g_py.GILRelease(gs);
    else g_main_tstate = g_py.SaveThread(); /* release the GIL: pythonfmu uses PyGILState_Ensure */
    if (bad) {
        const char *exe = strstr(info, "executable ");
        char exe_name[PATH_MAX] = "?";
        if (exe) { sscanf(exe + 11, "%4095[^,]", exe_name); }
        if (!strcmp(exe_name, "?")) snprintf(exe_name, sizeof exe_name, "python%s", c.version[0] ? c.version : "3");
        int suggest = c.built_with[0] && strcmp(c.built_with, exe_name) && is_file(c.built_with);
        if (missing[0]) {
            char pkgs[1024] = "";
            for (const char *p = missing; *p;) { /* names only: "numpy (..); x (..)" -> "numpy x" */
                char nm[128];
                if (sscanf(p, "%127[^ (;]", nm) == 1) cat(pkgs, sizeof pkgs, "%s%s", pkgs[0] ? " " : "", nm);
                const char *n = strstr(p, "; ");
                if (!n) break;
                p = n + 2;
            }
            snprintf(msg, cap, TAG "the slave's Python packages cannot be imported in %s, found via "
                     "%s: %s. Fix: install them into that environment (%s -m pip install %s)%s%s%s, or "
                     "set TTBI_FMU_SITE_PACKAGES to a directory that has them.%s%s",
                     info, c.origin, missing, exe_name, pkgs,
                     suggest ? ", or set TTBI_FMU_PYTHON=" : "", suggest ? c.built_with : "",
                     suggest ? " (the interpreter the FMU was built with)" : "",
                     tried[0] ? " Not usable before that: " : "", tried);
        } else
            snprintf(msg, cap, TAG "importing the slave module '%s' from %s failed in %s: %s", slavemod,
                     resources, info, err);
        return -1; /* Python stays initialized (harmless); the failure is reported each time */
    }
    dbg("import check ok: %s", info);

    /* ---- pythonfmu's binary ----------------------------------------------------------- */
    void *pf = dlopen(c.pythonfmu_binary, RTLD_NOW | RTLD_LOCAL);
    if (!pf) {
        snprintf(msg, cap, TAG "cannot load pythonfmu's binary: %s", dlerror());
        return -1;
    }
    pythonfmu_t p;
    memset(&p, 0, sizeof p);
#define X(name)                                                                            \
    if (!(*(void **)&p.name = dlsym(pf, #name))) {                                         \
        snprintf(msg, cap, TAG "pythonfmu's binary %s lacks %s", c.pythonfmu_binary, #name); \
        return -1;                                                                         \
    }
    FMI2_FUNCTIONS(X)
#undef X
    *(void **)&p.finalizePythonInterpreter = dlsym(pf, "finalizePythonInterpreter");
    P = p;
    g_pythonfmu = pf; /* never dlclose'd: it is NODELETE anyway (STB_GNU_UNIQUE symbols) */
    g_cfg = c;
    g_ready = 1;
    atexit(loader_atexit); /* after pythonfmu's static init -> runs before its destructors */
    if (!g_tkey_ok) g_tkey_ok = pthread_key_create(&g_tkey, thread_detach) == 0;
    if (version_warning[0]) snprintf(msg, cap, TAG "warning: %s", version_warning);
    return 0;
}

/* ------------------------------------------------------------------------------------ */
/* FMI functions                                                                         */
/* ------------------------------------------------------------------------------------ */

__attribute__((constructor)) static void loader_ctor(void) {
    Dl_info di;
    if (dladdr((void *)&loader_ctor, &di) && di.dli_fname) {
        if (!realpath(di.dli_fname, g_self)) copy(g_self, sizeof g_self, di.dli_fname);
    }
}

/* at dlclose of this shim: the key destructor must not outlive our code (the per-thread
 * Python thread states then stay allocated; harmless) */
__attribute__((destructor)) static void loader_dtor(void) {
    if (g_tkey_ok) pthread_key_delete(g_tkey);
    g_tkey_ok = 0;
}

FMI2_Export const char *fmi2GetTypesPlatform(void) {
    return g_ready ? P.fmi2GetTypesPlatform() : fmi2TypesPlatform; /* "default" */
}

FMI2_Export const char *fmi2GetVersion(void) {
    return g_ready ? P.fmi2GetVersion() : fmi2Version; /* "2.0" */
}

/* ------------------------------------------------------------------------------------ */
/* the buffer path of fmi2GetReal / fmi2SetReal (header, point 8)                        */
/* ------------------------------------------------------------------------------------ */

#define FAST_MIN 16          /* fewer values: pythonfmu's path is as fast               */
#define PYBUF_READ_ 0x100    /* PyBUF_READ, PyBUF_WRITE (Include/memoryobject.h)        */
#define PYBUF_WRITE_ 0x200

static int fast_api(void) {
    return g_py.SysGetObject && g_py.DictGetItem && g_py.DictDelItem &&
           g_py.LongFromUnsignedLong && g_py.GetAttrString && g_py.CallFunctionObjArgs &&
           g_py.MemoryViewFromMemory && g_py.ErrFetch && g_py.ObjectStr && g_py.ObjectIsTrue;
}

static void fast_release(inst_t *w) {
    if (!w->fast_get && !w->fast_set) return;
    int g = g_py.GILEnsure();
    if (w->fast_get) g_py.DecRef(w->fast_get);
    if (w->fast_set) g_py.DecRef(w->fast_set);
    w->fast_get = w->fast_set = NULL;
    g_py.GILRelease(g);
}

/* Right after pythonfmu's fmi2Instantiate, on the same thread: the slave it has just made
 * left a weak reference to itself in sys._ttbi_new_slaves[thread ident]
 * (orchestrator/fmu_runtime/slave.py); take its two buffer methods from it. */
static void fast_claim(inst_t *w) {
    fast_release(w);
    if (!fast_api()) return;
    int g = g_py.GILEnsure();
    PyObj *reg = g_py.SysGetObject("_ttbi_new_slaves");              /* borrowed */
    PyObj *key = reg ? g_py.LongFromUnsignedLong((unsigned long)pthread_self()) : NULL;
    PyObj *ref = key ? g_py.DictGetItem(reg, key) : NULL;            /* borrowed */
    PyObj *obj = ref ? g_py.CallFunctionObjArgs(ref, NULL) : NULL;   /* the slave or None */
    if (obj) {
        w->fast_get = g_py.GetAttrString(obj, "get_real_into");
        w->fast_set = g_py.GetAttrString(obj, "set_real_from");
        g_py.DecRef(obj);
    }
    if (ref) g_py.DictDelItem(reg, key);
    if (key) g_py.DecRef(key);
    g_py.ErrClear();
    g_py.GILRelease(g);
    if (!w->fast_get || !w->fast_set) fast_release(w);
    dbg("%s: buffer path for fmi2GetReal/fmi2SetReal: %s", w->name ? w->name : "?",
        w->fast_get ? "yes" : "no (through pythonfmu)");
}

/* 1: the slave served the call (status in *st); 0: it declined, use pythonfmu's path */
static int fast_call(inst_t *w, PyObj *fn, const fmi2ValueReference vr[], size_t nvr,
                     void *values, int writable, const char *fname, fmi2Status *st) {
    int g = g_py.GILEnsure(), served = 0;
    PyObj *a = g_py.MemoryViewFromMemory((char *)vr, (ssize_t)(nvr * sizeof *vr), PYBUF_READ_);
    PyObj *b = a ? g_py.MemoryViewFromMemory((char *)values, (ssize_t)(nvr * sizeof(fmi2Real)),
                                             writable ? PYBUF_WRITE_ : PYBUF_READ_) : NULL;
    PyObj *r = b ? g_py.CallFunctionObjArgs(fn, a, b, NULL) : NULL;
    if (r) {
        served = g_py.ObjectIsTrue(r) == 1;
        g_py.DecRef(r);
        *st = fmi2OK;
    } else {
        char text[1024] = "unknown error";
        PyObj *t = NULL, *v = NULL, *tb = NULL;
        g_py.ErrFetch(&t, &v, &tb);
        PyObj *str = v ? g_py.ObjectStr(v) : NULL;
        PyObj *u = str ? g_py.UnicodeAsUTF8String(str) : NULL;
        if (u) copy(text, sizeof text, g_py.BytesAsString(u));
        if (u) g_py.DecRef(u);
        if (str) g_py.DecRef(str);
        if (t) g_py.DecRef(t);
        if (v) g_py.DecRef(v);
        if (tb) g_py.DecRef(tb);
        g_py.ErrClear();
        loader_log(&w->host, w->name, fmi2Error, TAG "%s: the Python slave raised an exception: "
                   "%s", fname, text);
        *st = fmi2Error;
        served = 1;
    }
    if (b) g_py.DecRef(b);
    if (a) g_py.DecRef(a);
    g_py.ErrClear();
    g_py.GILRelease(g);
    return served;
}

static char *dupstr(const char *s) { return s ? strdup(s) : NULL; }

FMI2_Export fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                                          fmi2String resloc, const fmi2CallbackFunctions *cbs,
                                          fmi2Boolean visible, fmi2Boolean loggingOn) {
    char resources[PATH_MAX], msg[MSG_MAX] = "";
    if (type != fmi2CoSimulation) {
        loader_log(cbs, name, fmi2Error, TAG "this pythonfmu FMU supports co-simulation only");
        return NULL;
    }
    uri_to_path(resloc, resources, sizeof resources);
    if (!resources[0] || !is_dir(resources)) { /* fall back to <root>/resources */
        char root[PATH_MAX];
        copy(root, sizeof root, g_self);
        for (int i = 0; i < 3; i++) { char *s = strrchr(root, '/'); if (s) *s = 0; }
        snprintf(resources, sizeof resources, "%.4000s/resources", root);
    }
    pthread_mutex_lock(&g_lock);
    int rc = ensure_ready(resources, msg, sizeof msg);
    pthread_mutex_unlock(&g_lock);
    if (rc != 0) {
        loader_log(cbs, name, fmi2Error, "%s", msg);
        return NULL;
    }
    if (msg[0]) loader_log(cbs, name, fmi2Warning, "%s", msg);

    inst_t *w = calloc(1, sizeof *w);
    if (!w) return NULL;
    if (cbs) w->host = *cbs;
    w->cb = w->host;
    w->cb.logger = log_trampoline;
    w->cb.componentEnvironment = w;
    w->cb.stepFinished = NULL; /* pythonfmu has no asynchronous doStep */
    w->host_logging = loggingOn;
    w->name = dupstr(name);
    w->guid = dupstr(guid);
    w->resloc = dupstr(resloc);
    w->visible = visible;
    attach_thread_slow(w);
    w->inner = P.fmi2Instantiate(name, type, guid, resloc, &w->cb, visible, fmi2True);
    if (!w->inner) {
        loader_log(cbs, name, fmi2Error, TAG "pythonfmu's fmi2Instantiate failed (its message "
                   "is above)");
        free(w->name); free(w->guid); free(w->resloc); free(w);
        return NULL;
    }
    fast_claim(w);
    __atomic_add_fetch(&g_live, 1, __ATOMIC_RELAXED);
    return w;
}

/* A dead pythonfmu instance (a Python exception freed its objects, PySlaveInstance.cpp:632,
 * 617-625) is replaced by a new one; the old C++ object is deliberately leaked, since its
 * destructor would Py_DECREF the same objects again (double free). */
static int revive(inst_t *w) {
    fmi2Component c = P.fmi2Instantiate(w->name, fmi2CoSimulation, w->guid, w->resloc, &w->cb,
                                        w->visible, fmi2True);
    if (!c) return -1;
    w->inner = c;
    w->dead = 0;
    w->leaked++;
    fast_claim(w);
    return 0;
}

FMI2_Export void fmi2FreeInstance(fmi2Component c) {
    inst_t *w = (inst_t *)c;
    if (!w) return;
    begin(w);
    fast_release(w);
    if (!w->dead && w->inner) P.fmi2FreeInstance(w->inner);
    __atomic_sub_fetch(&g_live, 1, __ATOMIC_RELAXED);
    free(w->name); free(w->guid); free(w->resloc);
    free(w);
}

/* map pythonfmu's status: a Python exception (fmi2Fatal) is an instance error; a call during
 * which the slave logged an error (or a warning) returns fmi2Error (fmi2Warning) */
static inline fmi2Status finish(inst_t *w, fmi2Status st, const char *fn) {
    if (__builtin_expect(w->logged == fmi2OK && st == fmi2OK, 1)) return fmi2OK;
    if (st == fmi2Fatal && w->py_exception) {
        w->dead = 1;
        loader_log(&w->host, w->name, fmi2Error, TAG "%s: the Python slave raised an exception "
                   "(message above); returning fmi2Error instead of pythonfmu's fmi2Fatal. This "
                   "instance now accepts fmi2Reset, fmi2SetFMUstate (state saved before) and "
                   "fmi2FreeInstance; other calls return fmi2Error.", fn);
        return fmi2Error;
    }
    if (st < fmi2Error && w->logged >= fmi2Error) return fmi2Error;  /* slave logged an error */
    if (st == fmi2OK && w->logged == fmi2Warning) return fmi2Warning;
    return st;
}

static fmi2Status dead_call(inst_t *w, const char *fn) {
    loader_log(&w->host, w->name, fmi2Error, TAG "%s refused: this instance is in the error state "
               "after a Python exception; call fmi2Reset, fmi2SetFMUstate or fmi2FreeInstance.", fn);
    return fmi2Error;
}

/* forwarders: FWD refuses on a dead instance, FWD_ANY also forwards then (pythonfmu's
 * implementation of these does not touch the released Python objects). */
#define FWD(NAME, PARAMS, ARGS)                                                            \
    FMI2_Export fmi2Status NAME PARAMS {                                                   \
        inst_t *w = (inst_t *)c;                                                           \
        if (__builtin_expect(w == NULL, 0)) return fmi2Error;                              \
        if (__builtin_expect(w->dead, 0)) return dead_call(w, #NAME);                      \
        begin(w);                                                                          \
        return finish(w, P.NAME ARGS, #NAME);                                              \
    }
#define FWD_ANY(NAME, PARAMS, ARGS)                                                        \
    FMI2_Export fmi2Status NAME PARAMS {                                                   \
        inst_t *w = (inst_t *)c;                                                           \
        if (__builtin_expect(w == NULL, 0)) return fmi2Error;                              \
        begin(w);                                                                          \
        return finish(w, P.NAME ARGS, #NAME);                                              \
    }

FWD(fmi2SetupExperiment,
    (fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance, fmi2Real startTime,
     fmi2Boolean stopTimeDefined, fmi2Real stopTime),
    (w->inner, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime))
FWD(fmi2EnterInitializationMode, (fmi2Component c), (w->inner))
FWD(fmi2ExitInitializationMode, (fmi2Component c), (w->inner))
FWD(fmi2Terminate, (fmi2Component c), (w->inner))
/* fmi2GetReal / fmi2SetReal: FWD, but a block of FAST_MIN values or more is offered to the
 * slave's buffer method first (header, point 8) */
#define FWD_REAL(NAME, VALUE_T, FAST, WRITABLE)                                            \
    FMI2_Export fmi2Status NAME(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, \
                                VALUE_T value[]) {                                         \
        inst_t *w = (inst_t *)c;                                                           \
        if (__builtin_expect(w == NULL, 0)) return fmi2Error;                              \
        if (__builtin_expect(w->dead, 0)) return dead_call(w, #NAME);                      \
        begin(w);                                                                          \
        fmi2Status st;                                                                     \
        if (nvr >= FAST_MIN && w->FAST &&                                                  \
            fast_call(w, w->FAST, vr, nvr, (void *)value, WRITABLE, #NAME, &st))           \
            return st;                                                                     \
        return finish(w, P.NAME(w->inner, vr, nvr, value), #NAME);                         \
    }

FWD_REAL(fmi2GetReal, fmi2Real, fast_get, 1)
FWD(fmi2GetInteger,
    (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]),
    (w->inner, vr, nvr, value))
FWD(fmi2GetBoolean,
    (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]),
    (w->inner, vr, nvr, value))
FWD(fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]),
    (w->inner, vr, nvr, value))
FWD_REAL(fmi2SetReal, const fmi2Real, fast_set, 0)
FWD(fmi2SetInteger,
    (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]),
    (w->inner, vr, nvr, value))
FWD(fmi2SetBoolean,
    (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]),
    (w->inner, vr, nvr, value))
FWD(fmi2SetString,
    (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]),
    (w->inner, vr, nvr, value))
FWD(fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *state), (w->inner, state))
FWD(fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate state, size_t *size),
    (w->inner, state, size))
FWD(fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t size),
    (w->inner, state, bytes, size))
FWD(fmi2DeSerializeFMUstate,
    (fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *state),
    (w->inner, bytes, size, state))
FWD(fmi2DoStep,
    (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetFMUStatePriorToCurrentPoint),
    (w->inner, t, h, noSetFMUStatePriorToCurrentPoint))

/* Python-free in pythonfmu (fmi2.cpp: only logger / plain fields) or only Py_XDECREF of the
 * state object, which stays valid: forwarded even on a dead instance. */
FWD_ANY(fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate *state), (w->inner, state))
FWD_ANY(fmi2GetDirectionalDerivative,
        (fmi2Component c, const fmi2ValueReference vUnknown[], size_t nUnknown,
         const fmi2ValueReference vKnown[], size_t nKnown, const fmi2Real dvKnown[],
         fmi2Real dvUnknown[]),
        (w->inner, vUnknown, nUnknown, vKnown, nKnown, dvKnown, dvUnknown))
FWD_ANY(fmi2SetRealInputDerivatives,
        (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer order[],
         const fmi2Real value[]),
        (w->inner, vr, nvr, order, value))
FWD_ANY(fmi2GetRealOutputDerivatives,
        (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer order[],
         fmi2Real value[]),
        (w->inner, vr, nvr, order, value))
FWD_ANY(fmi2CancelStep, (fmi2Component c), (w->inner))
FWD_ANY(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Status *value),
        (w->inner, s, value))
FWD_ANY(fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Real *value),
        (w->inner, s, value))
FWD_ANY(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Integer *value),
        (w->inner, s, value))
FWD_ANY(fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value),
        (w->inner, s, value))
FWD_ANY(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind s, fmi2String *value),
        (w->inner, s, value))

/* pythonfmu always gets loggingOn = true (see log_trampoline); categories pass through. */
FMI2_Export fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn,
                                           size_t nCategories, const fmi2String categories[]) {
    inst_t *w = (inst_t *)c;
    if (!w) return fmi2Error;
    w->host_logging = loggingOn;
    begin(w);
    return finish(w, P.fmi2SetDebugLogging(w->inner, fmi2True, loggingOn ? nCategories : 0,
                                           categories), "fmi2SetDebugLogging");
}

FMI2_Export fmi2Status fmi2Reset(fmi2Component c) {
    inst_t *w = (inst_t *)c;
    if (!w) return fmi2Error;
    if (w->dead) {
        if (revive(w) != 0) return fmi2Error;
        return fmi2OK; /* a fresh pythonfmu instance is the reset state */
    }
    begin(w);
    fmi2Status st = finish(w, P.fmi2Reset(w->inner), "fmi2Reset");
    fast_claim(w); /* pythonfmu's reset makes a new Python slave (PySlaveInstance::initialize) */
    return st;
}

FMI2_Export fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    inst_t *w = (inst_t *)c;
    if (!w) return fmi2Error;
    if (w->dead) {
        if (revive(w) != 0) return fmi2Error;
        loader_log(&w->host, w->name, fmi2Warning, TAG "fmi2SetFMUstate after a Python "
                   "exception: re-created the slave, then restored the state");
    }
    begin(w);
    return finish(w, P.fmi2SetFMUstate(w->inner, state), "fmi2SetFMUstate");
}
