# REJECT: a list instead of a mapping.
# expect: line=1 field=(top level)  (the error names this file, line 1 and the field)
- just
- a list
