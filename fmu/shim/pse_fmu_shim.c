/*
 * The core of the binary of an out-of-process FMU: no Python in here.  The FMI 2.0 and
 * FMI 3.0 API layers (pse_fmi2.c, pse_fmi3.c; one of them is compiled with this file
 * into the FMU's binary) call the functions of pse_fmu_shim.h.
 *
 * Instantiation starts a worker process (resources/worker/worker.py under the Python
 * interpreter named in resources/worker/interpreter.txt, or $PSE_FMU_PYTHON) connected
 * by a Unix socket pair; every later FMI call of the instance is one request on that
 * socket and one reply (log frames, then a result frame).  Freeing the instance ends the
 * worker and reaps it.  The protocol is described in fmu/worker.py.
 *
 * A worker that dies (killed, crashed) makes the call that finds out, and every later
 * call of that instance, return Error; freeing the instance still frees it.  The worker
 * ends by itself when the socket closes (the host exited or was killed).
 *
 * Built by `pse fmu build`:
 *   gcc -shared -fPIC -O2 -fvisibility=hidden -I<fmi headers> pse_fmu_shim.c pse_fmi2.c (or pse_fmi3.c)
 */
#define _GNU_SOURCE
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

/* A host that exits (or unloads the binary) without freeing its instances: close the sockets,
 * so the workers see EOF and end, and reap them, so none is left behind as an orphan. */
__attribute__((destructor)) static void end_workers(void)
{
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
    c->magic = 0;
    free(c);
}

static int start_timeout_ms(void)
{
    const char* s = getenv("PSE_FMU_START_TIMEOUT");
    double v = s ? atof(s) : 600.0;
    return v > 0 ? (int)(v * 1000.0) : -1;
}

Inst* pse_inst(void* handle)
{
    Inst* i = (Inst*)handle;
    return (i && i->magic == INSTANCE_MAGIC) ? i : NULL;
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
    int sv[2];
    if (socketpair(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0, sv) != 0) {
        pse_log(c, PSE_ERROR, "%s: socketpair: %s", fn, strerror(errno));
        free_inst(c);
        return NULL;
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
    char* argv[] = {python, "-E", "-s", script, "--fd", "3", "--ppid", ppid, NULL};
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
        pse_log(c, PSE_ERROR, "%s: cannot start the worker %s %s: %s", fn, python, script, strerror(rc));
        free_inst(c);
        return NULL;
    }
    c->fd = sv[0];
    c->pid = pid;
    begin(c);
    put(c, "{", 1);
    put_json_str(c, "instance_name", instanceName, 1);
    put_json_str(c, "guid", token, 0);
    put_json_str(c, "resources", res, 0);
    put_json_str(c, "interpreter", python, 0);
    char flags[64];
    snprintf(flags, sizeof flags, ",\"visible\":%s,\"logging_on\":%s,\"fmi_version\":%d}",
             visible ? "true" : "false", loggingOn ? "true" : "false", api->fmi_version);
    put(c, flags, strlen(flags));
    pthread_mutex_lock(&live_lock);
    c->next = live;
    live = c;
    pthread_mutex_unlock(&live_lock);
    int s = call_counted(c, OP_INSTANTIATE, NULL, NULL, start_timeout_ms());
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
        call_counted(c, OP_FREE, NULL, NULL, 10000);
        if (!c->dead) {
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
