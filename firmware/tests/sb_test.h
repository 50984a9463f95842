/* sb_test: the firmware host tests' check macros (each check counts; a run ends "N passed, N failed"). */
#ifndef SB_TEST_H
#define SB_TEST_H

#include <stdio.h>

static int sb_test_failed_checks, sb_test_case_failed, sb_tests_passed, sb_tests_failed;

#define SB_CHECK(cond, ...)                                                                \
    do {                                                                                   \
        if (!(cond)) {                                                                     \
            fprintf(stderr, "  FAIL %s:%d: %s: ", __FILE__, __LINE__, #cond);              \
            fprintf(stderr, __VA_ARGS__);                                                  \
            fputc('\n', stderr);                                                           \
            sb_test_failed_checks++;                                                       \
            sb_test_case_failed = 1;                                                       \
        }                                                                                  \
    } while (0)

#define SB_RUN(fn)                                                                         \
    do {                                                                                   \
        sb_test_case_failed = 0;                                                           \
        fn();                                                                              \
        if (sb_test_case_failed) {                                                         \
            sb_tests_failed++;                                                             \
            printf("FAIL %s\n", #fn);                                                      \
        } else {                                                                           \
            sb_tests_passed++;                                                             \
            printf("ok   %s\n", #fn);                                                      \
        }                                                                                  \
    } while (0)

#define SB_DONE()                                                                          \
    do {                                                                                   \
        printf("%d passed, %d failed\n", sb_tests_passed, sb_tests_failed);                \
        return sb_tests_failed ? 1 : 0;                                                    \
    } while (0)

#endif
