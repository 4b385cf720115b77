/* Joins a running xcav stack and prints every plant state as one JSON line, in C: the message
 * struct from the contract's generated header (xcav.h), the transport from the project's C
 * client library (xcav_client.h, libxcav_c.a).
 *
 *   subscriber DOMAIN [COUNT [TIMEOUT_S]]     (DOMAIN "-": $XCAV_DOMAIN)
 *
 * It stops after COUNT states (0: no limit), after TIMEOUT_S seconds without one (default 10)
 * or on Ctrl-C, and exits 0 when it printed at least one state, 1 when it received none and 2
 * when it could not join the domain. */
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "xcav.h"
#include "xcav_client.h"

static volatile sig_atomic_t stop = 0;

static void on_signal(int sig) {
    (void)sig;
    stop = 1;
}

/* A float as the recorder writes it: a JSON number, or "NaN" / "Infinity" / "-Infinity". */
static void print_f64(double x) {
    if (isnan(x)) {
        printf("\"NaN\"");
    } else if (isinf(x)) {
        printf(x > 0 ? "\"Infinity\"" : "\"-Infinity\"");
    } else {
        printf("%.12g", x);
    }
}

int main(int argc, char **argv) {
    const char *domain = argc > 1 && strcmp(argv[1], "-") != 0 ? argv[1] : getenv("XCAV_DOMAIN");
    unsigned long long count = argc > 2 ? strtoull(argv[2], NULL, 10) : 0;
    double timeout_s = argc > 3 ? strtod(argv[3], NULL) : 10.0;
    if (domain == NULL || !(timeout_s > 0.0)) {
        fprintf(stderr, "usage: subscriber DOMAIN|- [COUNT [TIMEOUT_S > 0]] (- : $XCAV_DOMAIN)\n");
        return 2;
    }
    uint64_t timeout_ns = (uint64_t)(timeout_s * 1e9);
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);

    xcav_node *node = NULL;
    xcav_subscriber *states = NULL;
    /* Opens the service with the contract's settings, or creates it with them when the stack
     * has not started yet: either start order works. */
    if (xcav_node_create(domain, "c-subscriber", &node) != XCAV_OK
        || xcav_subscriber_create(node, "xcav/plant/state", &states) != XCAV_OK) {
        fprintf(stderr, "cannot join domain %s: %s\n", domain, xcav_last_error());
        xcav_node_drop(node);
        return 2;
    }

    unsigned long long printed = 0;
    int status = 0;
    while (!stop && (count == 0 || printed < count)) {
        xcav_PlantState s;
        /* Sleeps on the topic's event service until a state comes or the timeout passes. */
        int rc = xcav_subscriber_wait(states, &s, sizeof s, timeout_ns);
        if (rc == XCAV_NO_MESSAGE) {
            break;
        }
        if (rc != XCAV_OK) {
            fprintf(stderr, "receive failed: %s\n", xcav_last_error());
            status = 2;
            break;
        }
        printf("{\"tick\": %llu, \"time_s\": ", (unsigned long long)s.header.tick);
        print_f64(s.time_s);
        printf(", \"s\": [");
        for (unsigned i = 0; i < XCAV_N_CYLINDERS; i++) {
            if (i > 0) {
                printf(", ");
            }
            print_f64(s.s[i]);
        }
        printf("], \"dp_sys\": ");
        print_f64(s.dp_sys);
        printf(", \"faults\": %u}\n", (unsigned)s.faults);
        fflush(stdout);
        printed++;
    }

    xcav_subscriber_drop(states);
    xcav_node_drop(node);
    if (status == 0 && printed == 0) {
        fprintf(stderr, "no plant state in domain %s within %g s\n", domain, timeout_s);
        status = 1;
    }
    return status;
}
