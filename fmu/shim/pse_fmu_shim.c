/*
 * The core of the binary of an out-of-process FMU: no Python in here.  The FMI 2.0 and
 * FMI 3.0 API layers (pse_fmi2.c, pse_fmi3.c; one of them is compiled with this file
 * into the FMU's binary) call the functions of pse_fmu_shim.h.
 *
 * Instantiation starts a worker process (resources/worker/worker.py under the Python
 * interpreter named in resources/worker/interpreter.txt, or $PSE_FMU_PYTHON) connected
 * by a Unix socket pair; every later FMI call of the instance is one request on that
 * socket and one reply (log frames, then a result frame).  Freeing the instance resets the
 * worker and keeps it idle for the next instance of the FMU in this host process (see
 * "idle workers"), or ends the worker and reaps it.  The protocol is described in
 * fmu/worker.py.
 *
 * A worker that dies (killed, crashed) makes the call that finds out, and every later
 * call of that instance, return Error; freeing the instance still frees it.  The worker
 * ends by itself when the socket closes (the host exited or was killed).
 *
 * Built by `pse fmu build`:
 *   gcc -shared -fPIC -O2 -fvisibility=hidden -I<fmi headers> pse_fmu_shim.c pse_fmi2.c (or pse_fmi3.c)
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <math.h>
#include <poll.h>
#include <pthread.h>
#include <sched.h>
#include <signal.h>
#include <spawn.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <sys/uio.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "pse_fmu_shim.h"

extern char** environ;

/* the protocol's op codes: the same numbers in fmu/worker.py, which has a handler for each
 * (tests/fmu/test_fmu_safety.py reads both files and checks that they agree) */
enum {
    OP_INSTANTIATE = 1, OP_SETUP_EXPERIMENT = 2, OP_ENTER_INIT = 3, OP_EXIT_INIT = 4, OP_TERMINATE = 5,
    OP_RESET = 6, OP_FREE = 7, OP_SET_DEBUG_LOGGING = 8,
    OP_GET_REAL = 10, OP_GET_INTEGER = 11, OP_GET_BOOLEAN = 12, OP_GET_STRING = 13,
    OP_SET_REAL = 20, OP_SET_INTEGER = 21, OP_SET_BOOLEAN = 22, OP_SET_STRING = 23,
    OP_DO_STEP = 30, OP_CANCEL_STEP = 31, OP_GET_STATUS = 32,
    OP_GET_FMU_STATE = 40, OP_SET_FMU_STATE = 41, OP_FREE_FMU_STATE = 42, OP_SERIALIZE = 43, OP_DESERIALIZE = 44
};
enum { FRAME_LOG = 1, FRAME_RESULT = 2 };

#define INSTANCE_MAGIC 0x50534531u /* "PSE1" */

/* An FMU state handle handed to the host: the id of the state the worker keeps.  Each
 * instance lists the handles it handed out (Inst.states); a handle is looked up there by
 * its address before it is used, so another instance's, a freed or a made-up handle is
 * refused (Error) without being dereferenced. */
typedef struct {
    uint32_t id;
    unsigned char* blob; /* serialized bytes, cached between SerializedFMUstateSize and SerializeFMUstate */
    size_t blob_len;
} State;


typedef struct Inst {
    uint32_t magic;
    char* name;
    const PseApi* api; /* the FMI version's names and logger adapter */
    pse_fn logger;
    void* env;
    char opname[64];
    int fd;
    pid_t pid;
    int dead;
    unsigned char* req; /* request being built */
    size_t req_len, req_cap;
    unsigned char* rep; /* last reply payload */
    size_t rep_cap;
    char** strs; /* GetString results, valid until the next call */
    size_t nstrs;
    struct Inst* next; /* the live instances (ended when the host exits without freeing them) */
    /* values of the last snapshot (see fmu/worker.py), indexed by value reference */
    int have_snap;
    unsigned char* snap_type; /* 0 none, 1 Real, 2 Integer, 3 Boolean */
    double* snap_real;
    int* snap_int;
    double* quiet_lo; /* a Real input whose set only stores a value in (lo, hi): deferred; NaN: never */
    double* quiet_hi;
    size_t snap_cap;
    /* deferred SetReal values, sent with the next call that reaches the worker */
    uint32_t* pend_vr;
    double* pend_val;
    size_t npend, pend_cap;
    unsigned char* flush; /* their payload as a SET_REAL request */
    size_t flush_cap;
    /* the FMU states this instance handed out and has not freed */
    State** states;
    size_t nstates, states_cap;
    /* reuse of the worker (see "idle workers"): its key and worker script, NULL if off */
    char* key;
    char* script;
    int on_trial; /* the instantiate request goes to an idle worker: its loss is not the host's */
} Inst;

static pthread_mutex_t live_lock = PTHREAD_MUTEX_INITIALIZER;
static Inst* live = NULL;

/* ------------------------------------------------------------------ logging */
/* emit formatted text through the layer's logger adapter (plain text, no printf format) */
static void vemit(const PseApi* api, pse_fn logger, void* env, const char* instance, int status, const char* fmt,
                  va_list ap)
{
    if (!logger) return;
    char text[4096];
    vsnprintf(text, sizeof text, fmt, ap);
    api->emit(logger, env, instance ? instance : "?", status, status >= PSE_ERROR ? "logStatusError" : "logAll",
              text);
}

void pse_log_host(const PseApi* api, pse_fn logger, void* env, const char* instance, int status, const char* fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vemit(api, logger, env, instance, status, fmt, ap);
    va_end(ap);
}

void pse_log(Inst* c, int status, const char* fmt, ...)
{
    if (!c) return;
    va_list ap;
    va_start(ap, fmt);
    vemit(c->api, c->logger, c->env, c->name, status, fmt, ap);
    va_end(ap);
}

/* ------------------------------------------------------------------ request building */
static int reserve(Inst* c, size_t extra)
{
    if (c->req_len + extra <= c->req_cap) return 1;
    size_t cap = c->req_cap ? c->req_cap : 256;
    while (cap < c->req_len + extra) cap *= 2;
    unsigned char* p = realloc(c->req, cap);
    if (!p) return 0;
    c->req = p;
    c->req_cap = cap;
    return 1;
}
static void put(Inst* c, const void* p, size_t n)
{
    if (n && reserve(c, n)) {
        memcpy(c->req + c->req_len, p, n);
        c->req_len += n;
    }
}
static void put_u32(Inst* c, uint32_t v) { put(c, &v, 4); }
static void put_i32(Inst* c, int32_t v) { put(c, &v, 4); }
static void put_f64(Inst* c, double v) { put(c, &v, 8); }
static void put_str(Inst* c, const char* s)
{
    uint32_t n = s ? (uint32_t)strlen(s) : 0;
    put_u32(c, n);
    put(c, s, n);
}
static void begin(Inst* c) { c->req_len = 0; }

/* ------------------------------------------------------------------ transport */
/* send the n pieces of iov as one message (one system call where the socket takes it whole) */
static int send_iov(int fd, struct iovec* iov, int n)
{
    while (n) {
        struct msghdr m;
        memset(&m, 0, sizeof m);
        m.msg_iov = iov;
        m.msg_iovlen = (size_t)n;
        ssize_t k = sendmsg(fd, &m, MSG_NOSIGNAL);
        if (k < 0 && errno == EINTR) continue;
        if (k < 0) return 0;
        while (n && (size_t)k >= iov->iov_len) {
            k -= (ssize_t)iov->iov_len;
            iov++;
            n--;
        }
        if (n) {
            iov->iov_base = (char*)iov->iov_base + k;
            iov->iov_len -= (size_t)k;
        }
    }
    return 1;
}

/* read n bytes; timeout_ms < 0: no timeout.  0 on EOF, error or timeout */
static int recv_all(int fd, void* p, size_t n, int timeout_ms)
{
    char* q = p;
    while (n) {
        if (timeout_ms >= 0) {
            struct pollfd pfd = {fd, POLLIN, 0};
            int r = poll(&pfd, 1, timeout_ms);
            if (r < 0 && errno == EINTR) continue;
            if (r <= 0) return 0;
        }
        ssize_t k = recv(fd, q, n, 0);
        if (k < 0 && errno == EINTR) continue;
        if (k <= 0) return 0;
        q += k;
        n -= (size_t)k;
    }
    return 1;
}

/* Waiting for a reply by polling before blocking in the kernel.
 *
 * A call is a round trip to another process.  On a virtual machine whose other CPUs are
 * idle, waking a process blocked in recv goes through an idle virtual CPU, which can take
 * longer than the call itself (docs/fmu.md, Performance).  Polling keeps this thread's
 * CPU awake while the worker computes, and the worker polls for the next request after
 * its reply.  Both only while each call in flight in this process can have a CPU for its
 * worker and one for its caller: instances stepped in parallel keep the CPUs busy
 * anyway, and polling would take them from the workers.  The budget is
 * $PSE_FMU_SPIN_US (default 5000 us; 0: always block). */
#define SPIN_HINT 0x80000000u /* in a request's op: the worker may poll for the next request */
#define SETS_FIRST 0x40000000u /* in a doStep request's op: a SET_REAL payload precedes its own */

static int in_flight; /* calls of all instances of this process waiting for a reply */

static long spin_budget_us(void)
{
    static long budget = -1;
    if (budget < 0) {
        const char* s = getenv("PSE_FMU_SPIN_US");
        long v = s && *s ? strtol(s, NULL, 10) : 5000;
        budget = v < 0 ? 0 : v;
    }
    return budget;
}

static int may_spin(void)
{
    static long cpus = 0;
    if (cpus == 0) {
        long v = sysconf(_SC_NPROCESSORS_ONLN);
        cpus = v > 0 ? v : 1;
    }
    return spin_budget_us() > 0 && 2L * __atomic_load_n(&in_flight, __ATOMIC_RELAXED) <= cpus;
}

static double now_us(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec * 1e6 + ts.tv_nsec * 1e-3;
}

/* poll fd for input for up to the budget, while may_spin(); the caller then blocks */
static void spin_until_readable(int fd)
{
    double t0 = now_us();
    while (may_spin()) {
        struct pollfd pfd = {fd, POLLIN, 0};
        if (poll(&pfd, 1, 0) > 0) return;
        if (now_us() - t0 > (double)spin_budget_us()) return;
        sched_yield();
    }
}

/* wait up to ms for the worker to end; then kill it.  Returns the wait status (or -1). */
static int reap(pid_t pid, int ms)
{
    int st = 0;
    for (int waited = 0;; waited += 10) {
        pid_t r = waitpid(pid, &st, WNOHANG);
        if (r == pid) return st;
        if (r < 0 && errno != EINTR) return -1; /* not our child any more (SIGCHLD ignored by the host) */
        if (waited >= ms) break;
        struct timespec ts = {0, 10 * 1000 * 1000};
        nanosleep(&ts, NULL);
    }
    kill(pid, SIGKILL);
    while (waitpid(pid, &st, 0) < 0)
        if (errno != EINTR) return -1;
    return st;
}

static void describe_exit(int st, char* out, size_t n)
{
    if (st == -1) snprintf(out, n, "its exit status is unknown");
    else if (WIFSIGNALED(st)) snprintf(out, n, "it was killed by signal %d (%s)", WTERMSIG(st), strsignal(WTERMSIG(st)));
    else if (WIFEXITED(st)) snprintf(out, n, "it exited with status %d", WEXITSTATUS(st));
    else snprintf(out, n, "wait status %d", st);
}

static void worker_lost(Inst* c, const char* during)
{
    if (c->dead) return;
    c->dead = 1;
    if (c->fd >= 0) close(c->fd);
    c->fd = -1;
    char why[160];
    describe_exit(reap(c->pid, 2000), why, sizeof why);
    if (!c->on_trial)
        pse_log(c, PSE_ERROR, "the worker process (pid %d) of this instance ended during %s: %s; "
                "the instance can only be freed (%sFreeInstance)", (int)c->pid, during, why, c->api->prefix);
}


static const char* op_name(Inst* c, uint32_t op)
{
    const char* base;
    switch (op) {
    case OP_INSTANTIATE: return c->api->instantiate;
    case OP_SETUP_EXPERIMENT: return c->api->setup;
    case OP_ENTER_INIT: base = "EnterInitializationMode"; break;
    case OP_EXIT_INIT: base = "ExitInitializationMode"; break;
    case OP_TERMINATE: base = "Terminate"; break;
    case OP_RESET: base = "Reset"; break;
    case OP_FREE: base = "FreeInstance"; break;
    case OP_DO_STEP: base = "DoStep"; break;
    default: return "an FMI call";
    }
    snprintf(c->opname, sizeof c->opname, "%s%s", c->api->prefix, base);
    return c->opname;
}


/* send one request (op word, then the bytes a and b); read log frames and the result.
 * data/n: the result's data, valid until the next exchange */
static int exchange(Inst* c, uint32_t op, uint32_t flags, const void* a, size_t na, const void* b, size_t nb,
                           const unsigned char** data, size_t* n, int timeout_ms)
{
    uint32_t head[2] = {op | flags | (may_spin() ? SPIN_HINT : 0u), (uint32_t)(na + nb)};
    struct iovec iov[3] = {{head, 8}, {(void*)a, na}, {(void*)b, nb}};
    if (!send_iov(c->fd, iov, nb ? 3 : na ? 2 : 1)) {
        worker_lost(c, op_name(c, op));
        return PSE_ERROR;
    }
    spin_until_readable(c->fd);
    for (;;) {
        uint32_t h[2];
        if (!recv_all(c->fd, h, 8, timeout_ms)) break;
        if (h[1] + 1 > c->rep_cap) {
            unsigned char* p = realloc(c->rep, h[1] + 1);
            if (!p) break;
            c->rep = p;
            c->rep_cap = h[1] + 1;
        }
        if (!recv_all(c->fd, c->rep, h[1], timeout_ms)) break;
        c->rep[h[1]] = 0;
        if (h[0] == FRAME_LOG && h[1] >= 8) {
            int32_t status;
            uint32_t cl;
            memcpy(&status, c->rep, 4);
            memcpy(&cl, c->rep + 4, 4);
            if (8 + (size_t)cl > h[1]) continue;
            char cat[128];
            size_t k = cl < sizeof cat - 1 ? cl : sizeof cat - 1;
            memcpy(cat, c->rep + 8, k);
            cat[k] = 0;
            /* the worker writes a printf format (every '%' doubled): back to plain text */
            char* msg = (char*)c->rep + 8 + cl;
            size_t j = 0;
            for (size_t i = 0; msg[i]; i++) {
                msg[j++] = msg[i];
                if (msg[i] == '%' && msg[i + 1] == '%') i++;
            }
            msg[j] = 0;
            if (c->logger) c->api->emit(c->logger, c->env, c->name, (int)status, cat, msg);
            continue;
        }
        if (h[0] == FRAME_RESULT && h[1] >= 4) {
            int32_t status;
            memcpy(&status, c->rep, 4);
            if (data) *data = c->rep + 4;
            if (n) *n = h[1] - 4;
            return (int)status;
        }
        break; /* protocol error */
    }
    worker_lost(c, op_name(c, op));
    return PSE_ERROR;
}

/* the deferred sets as a SET_REAL payload in c->flush; its length (0: none, or no memory) */
static size_t flush_payload(Inst* c)
{
    size_t len = 4 + c->npend * 12;
    if (!c->npend) return 0;
    if (len > c->flush_cap) {
        unsigned char* p = realloc(c->flush, len);
        if (!p) return 0;
        c->flush = p;
        c->flush_cap = len;
    }
    uint32_t k = (uint32_t)c->npend;
    memcpy(c->flush, &k, 4);
    memcpy(c->flush + 4, c->pend_vr, c->npend * 4);
    memcpy(c->flush + 4 + c->npend * 4, c->pend_val, c->npend * 8);
    return len;
}

/* send the request built in c->req, after the deferred sets (with a doStep in its request,
 * before any other call in one of their own); read log frames and the result */
static int call_timeout(Inst* c, uint32_t op, const unsigned char** data, size_t* n, int timeout_ms)
{
    if (data) *data = NULL;
    if (n) *n = 0;
    if (op < OP_GET_REAL || op > OP_GET_STRING) c->have_snap = 0; /* anything but a get may change values */
    if (c->dead) {
        c->npend = 0;
        pse_log(c, PSE_ERROR, "%s: the worker process of this instance has ended; only %sFreeInstance is possible",
                op_name(c, op), c->api->prefix);
        return PSE_ERROR;
    }
    if (op == OP_FREE) c->npend = 0; /* nothing of the instance is left to see them */
    size_t nf = flush_payload(c);
    if (c->npend && !nf) {
        pse_log(c, PSE_ERROR, "%s: out of memory for the deferred %s values", op_name(c, op), c->api->set_real);
        return PSE_ERROR;
    }
    c->npend = 0;
    if (nf && op == OP_DO_STEP) return exchange(c, op, SETS_FIRST, c->flush, nf, c->req, c->req_len, data, n, timeout_ms);
    if (nf) {
        int s = exchange(c, OP_SET_REAL, 0, c->flush, nf, NULL, 0, NULL, NULL, timeout_ms);
        if (s > PSE_WARNING) {
            pse_log(c, s, "%s not made: the worker refused %s values the FMU had accepted (deferred)",
                    op_name(c, op), c->api->set_real);
            return s;
        }
    }
    return exchange(c, op, 0, c->req, c->req_len, NULL, 0, data, n, timeout_ms);
}

static int call_counted(Inst* c, uint32_t op, const unsigned char** data, size_t* n, int timeout_ms)
{
    __atomic_add_fetch(&in_flight, 1, __ATOMIC_RELAXED);
    int s = call_timeout(c, op, data, n, timeout_ms);
    __atomic_sub_fetch(&in_flight, 1, __ATOMIC_RELAXED);
    return s;
}

static int call(Inst* c, uint32_t op, const unsigned char** data, size_t* n)
{
    return call_counted(c, op, data, n, -1);
}

/* ------------------------------------------------------------------ snapshot of the values */
static int snap_reserve(Inst* c, size_t vr)
{
    if (vr < c->snap_cap) return 1;
    size_t cap = c->snap_cap ? c->snap_cap : 64;
    while (cap <= vr) cap *= 2;
    unsigned char* t = realloc(c->snap_type, cap);
    if (!t) return 0;
    c->snap_type = t;
    double* r = realloc(c->snap_real, cap * sizeof(double));
    if (!r) return 0;
    c->snap_real = r;
    int* i = realloc(c->snap_int, cap * sizeof(int));
    if (!i) return 0;
    c->snap_int = i;
    double* lo = realloc(c->quiet_lo, cap * sizeof(double));
    if (!lo) return 0;
    c->quiet_lo = lo;
    double* hi = realloc(c->quiet_hi, cap * sizeof(double));
    if (!hi) return 0;
    c->quiet_hi = hi;
    memset(c->snap_type + c->snap_cap, 0, cap - c->snap_cap);
    for (size_t k = c->snap_cap; k < cap; k++) c->quiet_lo[k] = c->quiet_hi[k] = NAN;
    c->snap_cap = cap;
    return 1;
}

/* read the snapshot in a reply's data; a malformed one is dropped.  After the values of
 * the three types comes the table of quiet inputs: uint32 k, k value references, k pairs
 * (lo, hi) of float64 */
static void snap_load(Inst* c, const unsigned char* d, size_t n)
{
    c->have_snap = 0;
    if (c->snap_type) memset(c->snap_type, 0, c->snap_cap);
    for (size_t k = 0; k < c->snap_cap; k++) c->quiet_lo[k] = c->quiet_hi[k] = NAN;
    size_t pos = 0;
    for (int kind = 1; kind <= 3; kind++) {
        uint32_t k;
        size_t w = kind == 1 ? 8 : 4;
        if (pos + 4 > n) return;
        memcpy(&k, d + pos, 4);
        pos += 4;
        if (pos + (size_t)k * (4 + w) > n) return;
        const unsigned char* vrs = d + pos;
        const unsigned char* vals = d + pos + (size_t)k * 4;
        for (uint32_t j = 0; j < k; j++) {
            uint32_t vr;
            memcpy(&vr, vrs + 4 * j, 4);
            if (!snap_reserve(c, vr)) return;
            c->snap_type[vr] = (unsigned char)kind;
            if (kind == 1) memcpy(&c->snap_real[vr], vals + 8 * j, 8);
            else memcpy(&c->snap_int[vr], vals + 4 * j, 4);
        }
        pos += (size_t)k * (4 + w);
    }
    uint32_t k;
    if (pos + 4 > n) return;
    memcpy(&k, d + pos, 4);
    pos += 4;
    if (pos + (size_t)k * 20 != n) return;
    for (uint32_t j = 0; j < k; j++) {
        uint32_t vr;
        memcpy(&vr, d + pos + 4 * j, 4);
        if (vr >= c->snap_cap || c->snap_type[vr] != 1) return;
        memcpy(&c->quiet_lo[vr], d + pos + 4 * (size_t)k + 16 * j, 8);
        memcpy(&c->quiet_hi[vr], d + pos + 4 * (size_t)k + 16 * j + 8, 8);
    }
    c->have_snap = 1;
}

/* keep a SetReal for the next call that reaches the worker, if every value goes to a
 * quiet input of the snapshot and lies in its range (a set the worker would answer with
 * PSE_OK and no message): 1 if kept, the snapshot then showing the new values */
static int defer_set(Inst* c, const uint32_t vr[], size_t n, const double value[])
{
    if (!c->have_snap || c->dead || n == 0) return 0;
    for (size_t i = 0; i < n; i++)
        if (vr[i] >= c->snap_cap || c->snap_type[vr[i]] != 1 ||
            !(c->quiet_lo[vr[i]] < value[i] && value[i] < c->quiet_hi[vr[i]]))
            return 0;
    if (c->npend + n > c->pend_cap) {
        size_t cap = c->pend_cap ? c->pend_cap : 16;
        while (cap < c->npend + n) cap *= 2;
        uint32_t* v = realloc(c->pend_vr, cap * sizeof(uint32_t));
        if (!v) return 0;
        c->pend_vr = v;
        double* x = realloc(c->pend_val, cap * sizeof(double));
        if (!x) return 0;
        c->pend_val = x;
        c->pend_cap = cap;
    }
    for (size_t i = 0; i < n; i++) {
        c->pend_vr[c->npend] = (uint32_t)vr[i];
        c->pend_val[c->npend++] = value[i];
        c->snap_real[vr[i]] = value[i];
    }
    return 1;
}

/* answer a get from the snapshot: 1 if every reference is there with this type */
static int snap_get(Inst* c, int kind, const uint32_t vr[], size_t n, void* out)
{
    if (!c->have_snap) return 0;
    for (size_t i = 0; i < n; i++)
        if (vr[i] >= c->snap_cap || c->snap_type[vr[i]] != kind) return 0;
    for (size_t i = 0; i < n; i++) {
        if (kind == 1) ((double*)out)[i] = c->snap_real[vr[i]];
        else ((int*)out)[i] = c->snap_int[vr[i]];
    }
    return 1;
}

static int read_first_line(const char* file, char* out, size_t n)
{
    FILE* f = fopen(file, "r");
    if (!f) return 0;
    int ok = fgets(out, (int)n, f) != NULL;
    fclose(f);
    if (!ok) return 0;
    size_t k = strlen(out);
    while (k && (out[k - 1] == '\n' || out[k - 1] == '\r' || out[k - 1] == ' ')) out[--k] = 0;
    return k > 0;
}

static void put_json_str(Inst* c, const char* key, const char* s, int first)
{
    char tmp[16];
    if (!first) put(c, ",", 1);
    put(c, "\"", 1);
    put(c, key, strlen(key));
    put(c, "\":\"", 3);
    for (const unsigned char* p = (const unsigned char*)(s ? s : ""); *p; p++) {
        if (*p == '"' || *p == '\\') {
            put(c, "\\", 1);
            put(c, p, 1);
        } else if (*p < 0x20) {
            snprintf(tmp, sizeof tmp, "\\u%04x", *p);
            put(c, tmp, strlen(tmp));
        } else put(c, p, 1);
    }
    put(c, "\"", 1);
}

static void unlink_live(Inst* c)
{
    pthread_mutex_lock(&live_lock);
    for (Inst** p = &live; *p; p = &(*p)->next)
        if (*p == c) {
            *p = c->next;
            break;
        }
    pthread_mutex_unlock(&live_lock);
}

static int start_timeout_ms(void)
{
    const char* s = getenv("PSE_FMU_START_TIMEOUT");
    double v = s ? atof(s) : 600.0;
    return v > 0 ? (int)(v * 1000.0) : -1;
}

/* ------------------------------------------------------------------ idle workers
 * A worker's start costs seconds (imports, ti.init, the kernels); building a model in a
 * process that built one costs milliseconds.  So freeing an instance does not end its
 * worker but asks it to reset (FREE with payload 1: it drops the instance's model, FMU
 * states and settings) and keeps it idle here, and the next instantiate of the same FMU in
 * this host process takes it and sends it the instantiate request: the model is built
 * from scratch, as in a fresh worker.  A worker refuses (its reply's byte 0) after a call
 * that raised an unexpected exception, and ends.  Workers are interchangeable only under
 * the same key: interpreter, worker script (the extracted FMU), guid, working directory
 * and environment (a host that changes a variable between instances gets a fresh worker
 * that sees the change).
 *
 * At most POOL_MAX idle workers; one is ended (its socket closed: EOF ends it) when it
 * has been idle $PSE_FMU_IDLE_TIMEOUT seconds (default 300), when its FMU's folder is gone
 * (hosts delete an extracted FMU after the simulation) or when it dies; a thread of this
 * binary watches them (once a second, only while there are idle workers) and reaps them.
 * A worker that died while idle is never handed out.  The host's exit ends and reaps them.
 * $PSE_FMU_REUSE=0 turns this off (every instance starts and ends its own worker).
 *
 * Hosts unload the binary after freeing its last instance (fmpy does); the pool must
 * outlive that to serve the next load, so the binary pins itself in memory
 * (RTLD_NODELETE) before it keeps a worker: a later dlopen of the same path finds it
 * loaded, and its destructor runs at the host's exit.  Without the pin nothing is kept.
 *
 * $PSE_FMU_SPARE_WORKERS=1: each instantiate also starts one more worker in the background,
 * unless one of the key is idle already, and warms it up (an instantiate and a free of its
 * own), so that a second instance created while the first lives finds it ready; it starts
 * alongside the instance's own worker (on a machine with a core to spare, both are ready
 * at about the same time). */
#define POOL_MAX 4

typedef struct {
    pid_t pid;
    int fd;
    int pending;  /* replies still to read: a spare's warm-up (its instantiate and free) */
    char* key;    /* what makes workers interchangeable (worker_key) */
    char* script; /* resources/worker/worker.py: gone, the FMU's folder was deleted */
    double until; /* the end of its idle time, s (CLOCK_MONOTONIC) */
} Idle;

static pthread_mutex_t pool_lock = PTHREAD_MUTEX_INITIALIZER;
static Idle pool[POOL_MAX];
static int npool;
static int watcher_on;   /* the thread that watches the idle workers runs */
static int pool_closing; /* the host exits: keep nothing more */

static int env_flag(const char* name, int dflt)
{
    const char* s = getenv(name);
    return s && *s ? strcmp(s, "0") != 0 : dflt;
}

static double idle_timeout_s(void)
{
    const char* s = getenv("PSE_FMU_IDLE_TIMEOUT");
    double v = s && *s ? atof(s) : 300.0;
    return v >= 0 ? v : 0.0;
}

/* make this binary stay loaded when the host unloads it (see above): 1 if it does */
static int pin_binary(void)
{
    static int pinned = -1;
    pthread_mutex_lock(&pool_lock);
    if (pinned < 0) {
        Dl_info info;
        pinned = dladdr((void*)&pin_binary, &info) && info.dli_fname &&
                 dlopen(info.dli_fname, RTLD_LAZY | RTLD_NOLOAD | RTLD_NODELETE) != NULL;
    }
    pthread_mutex_unlock(&pool_lock);
    return pinned;
}

/* the key of a worker started now: interpreter, script, guid, working directory and a
 * hash of the environment (the sum of its entries' FNV-1a hashes: order does not count) */
static char* worker_key(const char* python, const char* script, const char* guid)
{
    uint64_t sum = 0;
    for (char** e = environ; e && *e; e++) {
        uint64_t h = 1469598103934665603ULL;
        for (const unsigned char* p = (const unsigned char*)*e; *p; p++) h = (h ^ *p) * 1099511628211ULL;
        sum += h;
    }
    char cwd[PATH_MAX];
    if (!getcwd(cwd, sizeof cwd)) cwd[0] = 0;
    size_t n = strlen(python) + strlen(script) + strlen(guid ? guid : "") + strlen(cwd) + 32;
    char* key = malloc(n);
    if (key)
        snprintf(key, n, "%s\n%s\n%s\n%s\n%016llx", python, script, guid ? guid : "", cwd, (unsigned long long)sum);
    return key;
}

static void drop_idle(Idle* w)
{
    free(w->key);
    free(w->script);
    w->key = w->script = NULL;
}

/* the host forked: the child has none of the idle workers (they are the parent's
 * children) nor the watcher; it closes its copies of their sockets, so that they still
 * see EOF when the parent lets them go */
static void pool_prepare_fork(void) { pthread_mutex_lock(&pool_lock); }
static void pool_parent_fork(void) { pthread_mutex_unlock(&pool_lock); }
static void pool_child_fork(void)
{
    for (int i = 0; i < npool; i++) {
        close(pool[i].fd);
        drop_idle(&pool[i]);
    }
    npool = 0;
    watcher_on = 0;
    pthread_mutex_unlock(&pool_lock);
}

/* end idle workers taken out of the pool: close all their sockets first (they end in
 * parallel), then reap each (killed after 5 s, as in pse_free: it writes Taichi's cache) */
static void end_idle(Idle* ws, int n)
{
    for (int i = 0; i < n; i++) close(ws[i].fd);
    for (int i = 0; i < n; i++) {
        reap(ws[i].pid, 5000);
        drop_idle(&ws[i]);
    }
}

static void* watch_idle(void* arg)
{
    (void)arg;
    for (;;) {
        struct pollfd fds[POOL_MAX];
        pid_t pids[POOL_MAX];
        pthread_mutex_lock(&pool_lock);
        if (pool_closing || npool == 0) {
            watcher_on = 0;
            pthread_mutex_unlock(&pool_lock);
            return NULL;
        }
        int n = npool;
        for (int i = 0; i < n; i++) {
            fds[i] = (struct pollfd){pool[i].fd, 0, 0}; /* POLLHUP and POLLERR only: the worker ended */
            pids[i] = pool[i].pid;
        }
        pthread_mutex_unlock(&pool_lock);
        poll(fds, (nfds_t)n, 1000);
        Idle gone[POOL_MAX];
        int ngone = 0;
        double now = now_us() * 1e-6;
        pthread_mutex_lock(&pool_lock);
        for (int i = 0; i < npool;) {
            int died = 0;
            for (int j = 0; j < n; j++)
                if (pids[j] == pool[i].pid && fds[j].fd == pool[i].fd) died = fds[j].revents != 0;
            if (pool_closing || died || now > pool[i].until || access(pool[i].script, R_OK) != 0) {
                gone[ngone++] = pool[i];
                pool[i] = pool[--npool];
            } else i++;
        }
        pthread_mutex_unlock(&pool_lock);
        end_idle(gone, ngone);
    }
}

/* the watcher thread (detached), with every signal blocked: the host's signals go to its own threads */
static int start_watcher(void)
{
    pthread_t th;
    pthread_attr_t attr;
    sigset_t all, old;
    sigfillset(&all);
    pthread_attr_init(&attr);
    pthread_attr_setdetachstate(&attr, PTHREAD_CREATE_DETACHED);
    pthread_sigmask(SIG_SETMASK, &all, &old);
    int ok = pthread_create(&th, &attr, watch_idle, NULL) == 0;
    pthread_sigmask(SIG_SETMASK, &old, NULL);
    pthread_attr_destroy(&attr);
    return ok;
}

/* keep an idle worker; 0 (nothing kept, the caller still owns it) if the pool is full or off */
static int pool_put(pid_t pid, int fd, int pending, const char* key, const char* script)
{
    static int atfork_done;
    int kept = 0;
    double idle_s = idle_timeout_s(); /* read here: the watcher thread must not call getenv (setenv races) */
    pthread_mutex_lock(&pool_lock);
    if (!pool_closing && npool < POOL_MAX && idle_s > 0) {
        if (!atfork_done) atfork_done = pthread_atfork(pool_prepare_fork, pool_parent_fork, pool_child_fork) == 0;
        Idle w = {pid, fd, pending, strdup(key), strdup(script), now_us() * 1e-6 + idle_s};
        if (atfork_done && w.key && w.script && (watcher_on || start_watcher())) {
            watcher_on = 1;
            pool[npool++] = w;
            kept = 1;
        } else drop_idle(&w);
    }
    pthread_mutex_unlock(&pool_lock);
    return kept;
}

/* read a spare's warm-up replies: 1 if its instantiate succeeded and its free kept it */
static int drain_warm_up(int fd, int pending, int timeout_ms)
{
    unsigned char buf[4096];
    while (pending > 0) {
        uint32_t h[2];
        if (!recv_all(fd, h, 8, timeout_ms)) return 0;
        int32_t status = PSE_FATAL;
        unsigned char first = 0;
        for (uint32_t left = h[1], at = 0; left;) {
            uint32_t k = left < sizeof buf ? left : (uint32_t)sizeof buf;
            if (!recv_all(fd, buf, k, timeout_ms)) return 0;
            if (at == 0 && k >= 4) memcpy(&status, buf, 4);
            if (at == 0 && k >= 5) first = buf[4];
            left -= k;
            at += k;
        }
        if (h[0] != FRAME_RESULT) continue; /* log frames (errors) of the warm-up */
        if (status > PSE_WARNING) return 0;
        if (--pending == 0 && first != 1) return 0; /* the free's reply: 1, kept */
    }
    return 1;
}

/* an idle worker of this key, alive and warm, taken out of the pool: 1, or 0 if none */
static int pool_take(const char* key, pid_t* pid, int* fd)
{
    for (;;) {
        Idle w;
        int found = 0;
        pthread_mutex_lock(&pool_lock);
        for (int i = npool - 1; i >= 0 && !found; i--)
            if (strcmp(pool[i].key, key) == 0) {
                w = pool[i];
                for (int j = i; j + 1 < npool; j++) pool[j] = pool[j + 1];
                npool--;
                found = 1;
            }
        pthread_mutex_unlock(&pool_lock);
        if (!found) return 0;
        struct pollfd pfd = {w.fd, POLLIN, 0};
        int r = poll(&pfd, 1, 0);
        int alive = r >= 0 && !(pfd.revents & (POLLHUP | POLLERR | POLLNVAL)) && (w.pending || !(pfd.revents & POLLIN));
        if (alive && w.pending) alive = drain_warm_up(w.fd, w.pending, start_timeout_ms()); /* a spare: wait */
        if (alive) {
            *pid = w.pid;
            *fd = w.fd;
            drop_idle(&w);
            return 1;
        }
        end_idle(&w, 1); /* died while idle (or its warm-up failed): never handed out */
    }
}

/* A host that exits (or unloads the binary) without freeing its instances: close the sockets,
 * so the workers see EOF and end, and reap them, so none is left behind as an orphan.  The
 * idle workers likewise. */
__attribute__((destructor)) static void end_workers(void)
{
    Idle idle[POOL_MAX];
    pthread_mutex_lock(&pool_lock);
    pool_closing = 1;
    int nidle = npool;
    memcpy(idle, pool, sizeof idle);
    npool = 0;
    pthread_mutex_unlock(&pool_lock);
    for (int i = 0; i < nidle; i++) close(idle[i].fd);
    pthread_mutex_lock(&live_lock);
    for (Inst* c = live; c; c = c->next)
        if (!c->dead && c->fd >= 0) {
            close(c->fd);
            c->fd = -1;
        }
    for (Inst* c = live; c; c = c->next)
        if (!c->dead) {
            reap(c->pid, 2000);
            c->dead = 1;
        }
    pthread_mutex_unlock(&live_lock);
    for (int i = 0; i < nidle; i++) {
        reap(idle[i].pid, 2000);
        drop_idle(&idle[i]);
    }
}

static void free_inst(Inst* c)
{
    unlink_live(c);
    for (size_t i = 0; i < c->nstrs; i++) free(c->strs[i]);
    free(c->strs);
    free(c->req);
    free(c->rep);
    free(c->snap_type);
    free(c->snap_real);
    free(c->snap_int);
    free(c->quiet_lo);
    free(c->quiet_hi);
    free(c->pend_vr);
    free(c->pend_val);
    free(c->flush);
    for (size_t i = 0; i < c->nstates; i++) {
        free(c->states[i]->blob);
        free(c->states[i]);
    }
    free(c->states);
    free(c->name);
    free(c->key);
    free(c->script);
    c->magic = 0;
    free(c);
}

Inst* pse_inst(void* handle)
{
    Inst* i = (Inst*)handle;
    return (i && i->magic == INSTANCE_MAGIC) ? i : NULL;
}

/* Start `python -E -s script --fd 3 --ppid <pid>` on one end of a new socket pair: 1 and
 * its pid and our end, or 0 and why in err.  bundled: the interpreter is inside the FMU
 * (its libpython in <env>/lib). */
static int spawn_worker(const char* python, const char* script, int bundled, pid_t* pid_out, int* fd_out, char* err,
                        size_t nerr)
{
    int sv[2];
    if (socketpair(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0, sv) != 0) {
        snprintf(err, nerr, "socketpair: %s", strerror(errno));
        return 0;
    }
    if (sv[1] == 3) { /* dup2(3, 3) would keep close-on-exec */
        int t = fcntl(sv[1], F_DUPFD_CLOEXEC, 4);
        close(sv[1]);
        sv[1] = t;
    }
    posix_spawn_file_actions_t fa;
    posix_spawnattr_t attr;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_addopen(&fa, 0, "/dev/null", O_RDONLY, 0);
    posix_spawn_file_actions_adddup2(&fa, 2, 1); /* the worker's stdout is the host's stderr */
    posix_spawn_file_actions_adddup2(&fa, sv[1], 3);
    posix_spawnattr_init(&attr);
    sigset_t none, deflt;
    sigemptyset(&none);
    sigemptyset(&deflt);
    int sigs[] = {SIGPIPE, SIGTERM, SIGINT, SIGHUP, SIGCHLD, SIGUSR1, SIGUSR2, SIGQUIT, SIGALRM};
    for (size_t i = 0; i < sizeof sigs / sizeof *sigs; i++) sigaddset(&deflt, sigs[i]);
    posix_spawnattr_setsigmask(&attr, &none);
    posix_spawnattr_setsigdefault(&attr, &deflt);
    posix_spawnattr_setflags(&attr, POSIX_SPAWN_SETSIGMASK | POSIX_SPAWN_SETSIGDEF);
    char ppid[32];
    snprintf(ppid, sizeof ppid, "%d", (int)getpid());
    char* argv[] = {(char*)python, "-E", "-s", (char*)script, "--fd", "3", "--ppid", ppid, NULL};
    /* a bundled interpreter finds its libpython in <env>/lib */
    char** envp = environ;
    char** own_env = NULL;
    char* ld_path = NULL;
    if (bundled) {
        char libdir[PATH_MAX];
        snprintf(libdir, sizeof libdir, "%s", python);
        for (int up = 0; up < 2; up++) {
            char* slash = strrchr(libdir, '/');
            if (slash) *slash = 0;
        }
        const char* old = getenv("LD_LIBRARY_PATH");
        size_t n = 0;
        while (environ[n]) n++;
        own_env = calloc(n + 2, sizeof(char*));
        ld_path = malloc(strlen(libdir) + (old ? strlen(old) : 0) + 32);
        if (own_env && ld_path) {
            sprintf(ld_path, "LD_LIBRARY_PATH=%s/lib%s%s", libdir, old && *old ? ":" : "", old && *old ? old : "");
            size_t j = 0;
            for (size_t i = 0; i < n; i++)
                if (strncmp(environ[i], "LD_LIBRARY_PATH=", 16) != 0) own_env[j++] = environ[i];
            own_env[j++] = ld_path;
            own_env[j] = NULL;
            envp = own_env;
        }
    }
    pid_t pid;
    int rc = posix_spawn(&pid, python, &fa, &attr, argv, envp);
    free(own_env);
    free(ld_path);
    posix_spawn_file_actions_destroy(&fa);
    posix_spawnattr_destroy(&attr);
    close(sv[1]);
    if (rc != 0) {
        close(sv[0]);
        snprintf(err, nerr, "cannot start the worker %s %s: %s", python, script, strerror(rc));
        return 0;
    }
    *pid_out = pid;
    *fd_out = sv[0];
    return 1;
}

/* the instantiate request's payload (JSON) into c->req */
static void put_instantiate(Inst* c, const char* instance_name, const char* guid, const char* res, const char* python,
                            int visible, int logging_on, int fmi_version)
{
    begin(c);
    put(c, "{", 1);
    put_json_str(c, "instance_name", instance_name, 1);
    put_json_str(c, "guid", guid, 0);
    put_json_str(c, "resources", res, 0);
    put_json_str(c, "interpreter", python, 0);
    char flags[64];
    snprintf(flags, sizeof flags, ",\"visible\":%s,\"logging_on\":%s,\"fmi_version\":%d}",
             visible ? "true" : "false", logging_on ? "true" : "false", fmi_version);
    put(c, flags, strlen(flags));
}

/* $PSE_FMU_SPARE_WORKERS: start a worker for c's key in the background and send it its
 * warm-up (an instantiate and a free that keeps it, replies read when it is taken), unless
 * one of the key is idle already */
static void start_spare(Inst* c, const char* guid, const char* res, const char* python, int bundled)
{
    pthread_mutex_lock(&pool_lock);
    int have = pool_closing || npool >= POOL_MAX;
    for (int i = 0; i < npool && !have; i++) have = strcmp(pool[i].key, c->key) == 0;
    pthread_mutex_unlock(&pool_lock);
    if (have) return;
    pid_t pid;
    int fd;
    char err[PATH_MAX + 256];
    if (!spawn_worker(python, c->script, bundled, &pid, &fd, err, sizeof err)) return;
    Inst req = {0};
    put_instantiate(&req, "spare", guid, res, python, 0, 0, c->api->fmi_version);
    uint32_t head[2] = {OP_INSTANTIATE, (uint32_t)req.req_len}, keep[3] = {OP_FREE, 4, 1};
    struct iovec iov[3] = {{head, 8}, {req.req, req.req_len}, {keep, 12}};
    int sent = req.req && send_iov(fd, iov, 3);
    free(req.req);
    if (sent && pool_put(pid, fd, 2, c->key, c->script)) return;
    close(fd);
    reap(pid, 0); /* not warming up anything: no reason to wait */
}

Inst* pse_instantiate(const PseApi* api, const char* instanceName, const char* token, const char* resource_dir,
                      pse_fn logger, void* env, int visible, int loggingOn)
{
    Inst* c = calloc(1, sizeof *c);
    if (!c) return NULL;
    c->magic = INSTANCE_MAGIC;
    c->api = api;
    c->name = strdup(instanceName ? instanceName : "");
    c->logger = logger;
    c->env = env;
    c->fd = -1;
    const char* fmuResourceLocation = resource_dir;
    const char* fn = api->instantiate;
    char res[PATH_MAX], cfg[PATH_MAX + 64], script[PATH_MAX + 64], python[PATH_MAX], interp[PATH_MAX];
    snprintf(res, sizeof res, "%s", resource_dir ? resource_dir : "");
    for (size_t j = strlen(res); j > 1 && res[j - 1] == '/'; j--) res[j - 1] = 0;
    snprintf(script, sizeof script, "%s/worker/worker.py", res);
    snprintf(cfg, sizeof cfg, "%s/worker/interpreter.txt", res);
    const char* from = "$PSE_FMU_PYTHON";
    const char* env_py = getenv("PSE_FMU_PYTHON");
    if (env_py && *env_py) snprintf(interp, sizeof interp, "%s", env_py);
    else if (read_first_line(cfg, interp, sizeof interp)) from = cfg;
    else {
        pse_log(c, PSE_ERROR, "%s: cannot start the worker: no interpreter recorded in %s "
                "(resource location '%s'); set PSE_FMU_PYTHON to a Python that has taichi, numpy, scipy and pythonfmu",
                fn, cfg, fmuResourceLocation ? fmuResourceLocation : "(null)");
        free_inst(c);
        return NULL;
    }
    int bundled = interp[0] != '/'; /* relative: an environment inside the FMU (--bundle) */
    if (!bundled) snprintf(python, sizeof python, "%s", interp);
    else snprintf(python, sizeof python, "%s/%s", res, interp);
    /* hosts extract FMUs with tools that drop the executable bit */
    if (bundled && access(python, X_OK) != 0 && access(python, R_OK) == 0) chmod(python, 0755);
    if (access(python, X_OK) != 0) {
        pse_log(c, PSE_ERROR, "%s: cannot start the worker: the Python interpreter %s (from %s) %s; "
                "set PSE_FMU_PYTHON to a Python that has taichi, numpy, scipy and pythonfmu, or rebuild the FMU "
                "with `pse fmu build` in such an environment", fn, python, from,
                errno == ENOENT ? "does not exist" : "is not executable");
        free_inst(c);
        return NULL;
    }
    if (access(script, R_OK) != 0) {
        pse_log(c, PSE_ERROR, "%s: cannot start the worker: %s is missing (resource location '%s')", fn,
                script, fmuResourceLocation ? fmuResourceLocation : "(null)");
        free_inst(c);
        return NULL;
    }
    /* reuse: an instance whose worker may be kept at its free, or taken from the idle ones */
    if (env_flag("PSE_FMU_REUSE", 1) && pin_binary()) {
        c->key = worker_key(python, script, token);
        c->script = strdup(script);
        if (!c->key || !c->script) {
            free(c->key);
            free(c->script);
            c->key = c->script = NULL;
        }
    }
    int reused = c->key && pool_take(c->key, &c->pid, &c->fd);
    /* the spare warms up while this instance's worker does (or builds its model) */
    if (c->key && env_flag("PSE_FMU_SPARE_WORKERS", 0)) start_spare(c, token, res, python, bundled);
    int s;
    for (int linked = 0;;) {
        if (!reused) {
            char err[2 * PATH_MAX + 256];
            if (!spawn_worker(python, script, bundled, &c->pid, &c->fd, err, sizeof err)) {
                pse_log(c, PSE_ERROR, "%s: %s", fn, err);
                free_inst(c);
                return NULL;
            }
            c->dead = 0;
        }
        if (!linked) {
            pthread_mutex_lock(&live_lock);
            c->next = live;
            live = c;
            pthread_mutex_unlock(&live_lock);
            linked = 1;
        }
        put_instantiate(c, instanceName, token, res, python, visible, loggingOn, api->fmi_version);
        c->on_trial = reused;
        s = call_counted(c, OP_INSTANTIATE, NULL, NULL, start_timeout_ms());
        c->on_trial = 0;
        if (!(reused && c->dead)) break;
        /* the idle worker ended before it answered (killed just as it was taken, before
         * its socket closed): the instance gets a fresh one, the host never hears of it */
        reused = 0;
    }
    if (s > PSE_WARNING) {
        if (!c->dead) {
            close(c->fd);
            c->fd = -1;
            reap(c->pid, 5000);
        }
        pse_log(c, PSE_ERROR, "%s failed: the worker (%s %s) could not set up the model "
                "(see the messages before)", fn, python, script);
        free_inst(c);
        return NULL;
    }
    return c;
}

void pse_free(Inst* c)
{
    if (!c) return;
    if (!c->dead) {
        begin(c);
        /* payload 1: reset and stay, for another instance (the reply's byte: 1 if it did) */
        int keep = c->key && env_flag("PSE_FMU_REUSE", 1);
        if (keep) put_u32(c, 1);
        const unsigned char* d;
        size_t len;
        int s = call_counted(c, OP_FREE, &d, &len, 10000);
        keep = keep && !c->dead && s <= PSE_WARNING && len == 1 && d[0] == 1;
        if (keep && pool_put(c->pid, c->fd, 0, c->key, c->script)) c->fd = -1;
        else if (!c->dead) {
            close(c->fd);
            c->fd = -1;
            reap(c->pid, 5000);
        }
    }
    free_inst(c);
}

/* ------------------------------------------------------------------ calls */
#define CHECK(c) \
    if (!(c)) return PSE_ERROR;

int pse_set_debug_logging(Inst* c, int on, size_t n, const char* const categories[])
{
    CHECK(c)
    begin(c);
    put_i32(c, on ? 1 : 0);
    put_u32(c, (uint32_t)n);
    for (size_t i = 0; i < n; i++) put_str(c, categories[i]);
    return call(c, OP_SET_DEBUG_LOGGING, NULL, NULL);
}

int pse_setup_experiment(Inst* c, int tolerance_defined, double tolerance, double start, int stop_defined, double stop)
{
    CHECK(c)
    begin(c);
    put_i32(c, tolerance_defined ? 1 : 0);
    put_f64(c, tolerance);
    put_f64(c, start);
    put_i32(c, stop_defined ? 1 : 0);
    put_f64(c, stop);
    return call(c, OP_SETUP_EXPERIMENT, NULL, NULL);
}

static int simple(Inst* c, uint32_t op)
{
    CHECK(c)
    begin(c);
    return call(c, op, NULL, NULL);
}
int pse_enter_init(Inst* c) { return simple(c, OP_ENTER_INIT); }
int pse_terminate(Inst* c) { return simple(c, OP_TERMINATE); }
int pse_reset(Inst* c) { return simple(c, OP_RESET); }
int pse_cancel_step(Inst* c) { return simple(c, OP_CANCEL_STEP); }

int pse_exit_init(Inst* c)
{
    CHECK(c)
    begin(c);
    const unsigned char* d;
    size_t len;
    int s = call(c, OP_EXIT_INIT, &d, &len);
    if (s <= PSE_WARNING && len) snap_load(c, d, len);
    return s;
}

static void put_vrs(Inst* c, const uint32_t vr[], size_t n)
{
    put_u32(c, (uint32_t)n);
    for (size_t i = 0; i < n; i++) put_u32(c, vr[i]);
}

/* values of n variables of one kind: from the snapshot of the last reply where it has
 * them, else from the worker */
int pse_get(Inst* c, int kind, const uint32_t vr[], size_t n, void* values)
{
    CHECK(c)
    if (snap_get(c, kind, vr, n, values)) return PSE_OK;
    size_t width = kind == PSE_REAL ? 8 : 4;
    uint32_t op = kind == PSE_REAL ? OP_GET_REAL : kind == PSE_INTEGER ? OP_GET_INTEGER : OP_GET_BOOLEAN;
    begin(c);
    put_vrs(c, vr, n);
    const unsigned char* d;
    size_t len;
    int s = call(c, op, &d, &len);
    if (s <= PSE_WARNING) {
        if (len != n * width) return PSE_ERROR;
        memcpy(values, d, len);
    }
    return s;
}

int pse_set(Inst* c, int kind, const uint32_t vr[], size_t n, const void* values)
{
    CHECK(c)
    if (kind == PSE_REAL && defer_set(c, vr, n, values)) return PSE_OK;
    size_t width = kind == PSE_REAL ? 8 : 4;
    uint32_t op = kind == PSE_REAL ? OP_SET_REAL : kind == PSE_INTEGER ? OP_SET_INTEGER : OP_SET_BOOLEAN;
    begin(c);
    put_vrs(c, vr, n);
    put(c, values, n * width);
    return call(c, op, NULL, NULL);
}

int pse_get_strings(Inst* c, const uint32_t vr[], size_t n, const char* values[])
{
    CHECK(c)
    begin(c);
    put_vrs(c, vr, n);
    const unsigned char* d;
    size_t len;
    int s = call(c, OP_GET_STRING, &d, &len);
    if (s > PSE_WARNING) return s;
    for (size_t i = 0; i < c->nstrs; i++) free(c->strs[i]);
    free(c->strs);
    c->strs = calloc(n ? n : 1, sizeof(char*));
    c->nstrs = 0;
    if (!c->strs) return PSE_ERROR;
    size_t pos = 0;
    for (size_t i = 0; i < n; i++) {
        uint32_t k;
        if (pos + 4 > len) return PSE_ERROR;
        memcpy(&k, d + pos, 4);
        pos += 4;
        if (pos + k > len) return PSE_ERROR;
        char* str = malloc((size_t)k + 1);
        if (!str) return PSE_ERROR;
        memcpy(str, d + pos, k);
        str[k] = 0;
        pos += k;
        c->strs[c->nstrs++] = str;
        values[i] = str;
    }
    return s;
}

int pse_set_strings(Inst* c, const uint32_t vr[], size_t n, const char* const values[])
{
    CHECK(c)
    begin(c);
    put_vrs(c, vr, n);
    for (size_t i = 0; i < n; i++) put_str(c, values[i]);
    return call(c, OP_SET_STRING, NULL, NULL);
}

int pse_do_step(Inst* c, double t, double h, int no_set_prior)
{
    CHECK(c)
    begin(c);
    put_f64(c, t);
    put_f64(c, h);
    put_i32(c, no_set_prior ? 1 : 0);
    const unsigned char* d;
    size_t len;
    int s = call(c, OP_DO_STEP, &d, &len);
    if (s <= PSE_DISCARD && len) snap_load(c, d, len);
    return s;
}

int pse_status(Inst* c, int kind, int which, void* out, size_t size)
{
    CHECK(c)
    if (!out) return PSE_ERROR;
    begin(c);
    put_i32(c, kind);
    put_i32(c, which);
    const unsigned char* d;
    size_t len;
    int s = call(c, OP_GET_STATUS, &d, &len);
    if (s <= PSE_WARNING) {
        if (len != size) return PSE_ERROR;
        memcpy(out, d, size);
    }
    return s;
}

/* ------------------------------------------------------------------ FMU state */
/* the live state of instance c at address s, or NULL (s is compared, never dereferenced) */
static State* state_of(Inst* c, void* s)
{
    for (size_t i = 0; s && i < c->nstates; i++)
        if ((void*)c->states[i] == s) return c->states[i];
    return NULL;
}

/* the handle s of an FMU state call: a live state of c, else logged and NULL */
static State* known_state(Inst* c, void* s, const char* what)
{
    State* st = state_of(c, s);
    if (!st)
        pse_log(c, PSE_ERROR, "%s: %p is not a live FMU state of this instance (another instance's, freed, or never "
                "handed out); state unchanged", what, s);
    return st;
}

static void forget_state(Inst* c, State* st)
{
    for (size_t i = 0; i < c->nstates; i++)
        if (c->states[i] == st) {
            c->states[i] = c->states[--c->nstates];
            break;
        }
    free(st->blob);
    free(st);
}

/* a GET/DESERIALIZE reply: the worker's state id into the handle old (kept) or a new one */
static int new_or_update_state(Inst* c, int s, const unsigned char* d, size_t len, void** state, State* old)
{
    if (s > PSE_WARNING) return s;
    if (len != 4) return PSE_ERROR;
    State* st = old;
    if (!st) {
        if (c->nstates == c->states_cap) {
            size_t cap = c->states_cap ? 2 * c->states_cap : 8;
            State** p = realloc(c->states, cap * sizeof *p);
            if (!p) return PSE_ERROR;
            c->states = p;
            c->states_cap = cap;
        }
        st = calloc(1, sizeof *st);
        if (!st) return PSE_ERROR;
        c->states[c->nstates++] = st;
    }
    memcpy(&st->id, d, 4);
    free(st->blob);
    st->blob = NULL;
    st->blob_len = 0;
    *state = st;
    return s;
}

/* *state NULL asks for a new state, else it is one to overwrite (both standards) */
static int state_in_out(Inst* c, void** state, const char* what, State** old)
{
    *old = NULL;
    if (!state) {
        pse_log(c, PSE_ERROR, "%s: the FMU state argument is NULL", what);
        return 0;
    }
    if (*state && !(*old = known_state(c, *state, what))) return 0;
    return 1;
}

int pse_get_state(Inst* c, void** state, const char* what)
{
    CHECK(c)
    State* old;
    if (!state_in_out(c, state, what, &old)) return PSE_ERROR;
    begin(c);
    put_u32(c, old ? old->id : 0);
    const unsigned char* d;
    size_t len;
    int s = call(c, OP_GET_FMU_STATE, &d, &len);
    return new_or_update_state(c, s, d, len, state, old);
}

int pse_set_state(Inst* c, void* state, const char* what)
{
    CHECK(c)
    State* st = known_state(c, state, what);
    if (!st) return PSE_ERROR;
    begin(c);
    put_u32(c, st->id);
    const unsigned char* d;
    size_t len;
    int s = call(c, OP_SET_FMU_STATE, &d, &len);
    if (s <= PSE_WARNING && len) snap_load(c, d, len);
    return s;
}

int pse_free_state(Inst* c, void** state, const char* what)
{
    CHECK(c)
    if (!state || !*state) return PSE_OK;
    State* st = known_state(c, *state, what);
    if (!st) return PSE_ERROR;
    int s = PSE_OK;
    if (!c->dead) {
        begin(c);
        put_u32(c, st->id);
        s = call(c, OP_FREE_FMU_STATE, NULL, NULL);
    }
    forget_state(c, st);
    *state = NULL;
    return s;
}

static int fetch_blob(Inst* c, State* st)
{
    if (st->blob) return PSE_OK;
    begin(c);
    put_u32(c, st->id);
    const unsigned char* d;
    size_t len;
    int s = call(c, OP_SERIALIZE, &d, &len);
    if (s > PSE_WARNING) return s;
    st->blob = malloc(len ? len : 1);
    if (!st->blob) return PSE_ERROR;
    memcpy(st->blob, d, len);
    st->blob_len = len;
    return s;
}

int pse_state_size(Inst* c, void* state, size_t* size, const char* what)
{
    CHECK(c)
    State* st = known_state(c, state, what);
    if (!st || !size) return PSE_ERROR;
    int s = fetch_blob(c, st);
    if (s <= PSE_WARNING) *size = st->blob_len;
    return s;
}

int pse_serialize_state(Inst* c, void* state, unsigned char* buf, size_t size, const char* what)
{
    CHECK(c)
    State* st = known_state(c, state, what);
    if (!st) return PSE_ERROR;
    int s = fetch_blob(c, st);
    if (s > PSE_WARNING) return s;
    if (size < st->blob_len || (st->blob_len && !buf)) {
        pse_log(c, PSE_ERROR, "%s: buffer of %zu bytes, the state needs %zu", what, size, st->blob_len);
        return PSE_ERROR;
    }
    memcpy(buf, st->blob, st->blob_len);
    return s;
}

int pse_deserialize_state(Inst* c, const unsigned char* buf, size_t size, void** state, const char* what)
{
    CHECK(c)
    State* old;
    if (!state_in_out(c, state, what, &old)) return PSE_ERROR;
    if (size && !buf) {
        pse_log(c, PSE_ERROR, "%s: serializedState is NULL", what);
        return PSE_ERROR;
    }
    begin(c);
    put_u32(c, old ? old->id : 0);
    put(c, buf, size);
    const unsigned char* d;
    size_t len;
    int s = call(c, OP_DESERIALIZE, &d, &len);
    return new_or_update_state(c, s, d, len, state, old);
}
