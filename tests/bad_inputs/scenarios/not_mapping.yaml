# REJECT: a list
# expect: line=1 field=(top level)
- name: bad
- duration_s: 2
